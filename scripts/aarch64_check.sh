#!/usr/bin/env bash
# Cross-build the runtime (e2enav: lib + bin `e2enav`) and the ROS 2 bridge (e2enav_ros2) for
# aarch64-unknown-linux-gnu (Raspberry Pi 4 class, Cortex-A72) and run their unit tests and the
# tract-vs-PyTorch parity test (tests/model_parity.rs) under qemu-user.
#
# Toolchain: rustup cannot download targets on this machine, so this uses Debian 12's rustc-web /
# cargo-web (with the multiarch std for arm64), the aarch64 cross gcc and qemu-user. They install
# as /usr/bin/{rustc,cargo}, which rustup's proxies shadow on PATH; every cargo call below goes to
# /usr/bin/cargo with RUSTC=/usr/bin/rustc. See ../shared/REFERENCE.md (beside the checkout),
# "Robot-class compute (aarch64)".
#
# Usage: scripts/aarch64_check.sh        (as root for the one-time package install)
# Env:   JOBS (default 2) - cargo -j.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)

JOBS=${JOBS:-2}
TARGET=aarch64-unknown-linux-gnu
# A separate target dir inside the ignored target/ folder: the host build (target/release) is untouched.
export CARGO_TARGET_DIR="$REPO/target/aarch64-cross"
# No debug info: it is most of every binary's size (see [profile.release] in Cargo.toml).
export CARGO_PROFILE_RELEASE_DEBUG=false
export CARGO_TERM_COLOR=never

CARGO=/usr/bin/cargo
export RUSTC=/usr/bin/rustc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar
# `-L /`, not `-L /usr/aarch64-linux-gnu`: the latter mixes the cross sysroot's loader with
# libc6:arm64 and every thread spawn then spins forever.
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /"
# qemu's default `-cpu max` has SVE, and tract's SVE kernels run ~18x slower under qemu 7.2.
export QEMU_CPU=cortex-a72
export TRACT_SVE_DISABLE=true
# qemu-user shows the host's /proc/cpuinfo, so tract cannot detect the core: name it.
export TRACT_CPU_AARCH64_KIND=a72

CARGO_FLAGS=(--release --locked --target "$TARGET" -j "$JOBS")
LOGDIR="$CARGO_TARGET_DIR/check-logs"

phase() { printf '\n==== %s  [%s]\n' "$*" "$(date '+%F %T')"; }
T0=$SECONDS

# ---------------------------------------------------------------------------------------------
# 1. Packages (idempotent: nothing is installed when everything is present).
# ---------------------------------------------------------------------------------------------
phase "1/4 packages"
t=$SECONDS
PKGS=(rustc-web cargo-web libstd-rust-web-dev:arm64 gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user file)
missing=()
for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}\n' "$p" 2>/dev/null | grep -q '^install ok installed$' || missing+=("$p")
done
if ((${#missing[@]})); then
    echo "missing: ${missing[*]}"
    if [[ $(id -u) -ne 0 ]]; then
        echo "error: installing packages needs root (apt-get); run as root or install: ${missing[*]}" >&2
        exit 1
    fi
    dpkg --print-foreign-architectures | grep -qx arm64 || dpkg --add-architecture arm64
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
else
    echo "all present: ${PKGS[*]}"
fi
for tool in "$CARGO" "$RUSTC" aarch64-linux-gnu-gcc aarch64-linux-gnu-ar qemu-aarch64 file; do
    command -v "$tool" >/dev/null || { echo "error: $tool not found after install" >&2; exit 1; }
done
"$RUSTC" --version
"$CARGO" --version
qemu-aarch64 --version | head -n 1
aarch64-linux-gnu-gcc --version | head -n 1
T_INSTALL=$((SECONDS - t))

# The tests find config/runtime.toml from the test binary's place: the first of the five folders
# above it that holds config/ (msgs::worlds::bundled_config_dir; a checkout's target/<profile>/deps
# or an install prefix). Here the binaries sit one level deeper than in a checkout's default
# layout (target/aarch64-cross/<triple>/release/deps: the checkout is the sixth folder up), so
# without help six tests fail for layout reasons alone, not for aarch64 ones (config.rs
# shipped_config_is_valid, the three runtime.rs loop tests, worlds.rs every_listed_world_has_a_file,
# model_parity shipped_config_loads_both_policies). A link target/aarch64-cross/config -> the
# checkout's config/ (inside the ignored target/; like an install prefix) keeps them running
# unmodified: the paths the config names resolve, and canonicalise, to the checkout's files.
mkdir -p "$CARGO_TARGET_DIR" "$LOGDIR"
ln -sfn ../../config "$CARGO_TARGET_DIR/config"

# ---------------------------------------------------------------------------------------------
# 2. Build: the binaries, then every test binary run below (so step 3 only runs them).
# ---------------------------------------------------------------------------------------------
# Each test step: "name|cargo test arguments". One test binary per step.
TESTS=(
    "e2enav (lib)|-p e2enav --lib"
    "e2enav_msgs (lib)|-p e2enav_msgs --lib"
    "e2enav_planning (lib)|-p e2enav_planning --lib"
    "e2enav_ros2 (lib)|-p e2enav_ros2 --lib"
    "e2enav model_parity|-p e2enav --test model_parity"
)
# Tests excluded by name under emulation: none needed (the unit tests here need no Python, no
# network namespace and no real-time privileges; realtime.rs only tests the no-op and error
# paths). Add `--skip NAME` to SKIP with a reason if one ever has to go.
SKIP=()

phase "2/4 build ($TARGET, release, -j $JOBS, CARGO_TARGET_DIR=${CARGO_TARGET_DIR#"$REPO"/})"
t=$SECONDS
"$CARGO" build "${CARGO_FLAGS[@]}" -p e2enav --lib --bin e2enav
"$CARGO" build "${CARGO_FLAGS[@]}" -p e2enav_ros2
for entry in "${TESTS[@]}"; do
    read -r -a args <<<"${entry#*|}"
    "$CARGO" test "${CARGO_FLAGS[@]}" --no-run "${args[@]}"
done
T_BUILD=$((SECONDS - t))

BIN_DIR="$CARGO_TARGET_DIR/$TARGET/release"
phase "binaries"
for b in e2enav e2enav-ros2; do
    file "$BIN_DIR/$b"
    file -L "$BIN_DIR/$b" | grep -q 'ARM aarch64' || { echo "error: $b is not an aarch64 ELF" >&2; exit 1; }
    printf '%-12s %10d bytes (%s)\n' "$b" "$(stat -c %s "$BIN_DIR/$b")" "$(du -h "$BIN_DIR/$b" | cut -f1)"
done
# A smoke run of each binary under qemu (prints its help; no IPC, no model).
for b in e2enav e2enav-ros2; do
    qemu-aarch64 -L / "$BIN_DIR/$b" --help >/dev/null && echo "$b --help under qemu: ok"
done

# ---------------------------------------------------------------------------------------------
# 3. Tests under qemu (the runner above). Every step runs; failures are collected.
# ---------------------------------------------------------------------------------------------
phase "3/4 tests under qemu-aarch64 (QEMU_CPU=$QEMU_CPU, TRACT_CPU_AARCH64_KIND=$TRACT_CPU_AARCH64_KIND)"
t=$SECONDS
declare -a SUMMARY=()
failures=0
i=0
for entry in "${TESTS[@]}"; do
    name=${entry%%|*}
    read -r -a args <<<"${entry#*|}"
    i=$((i + 1))
    log="$LOGDIR/test_$i.log"
    echo "---- $name: cargo test ${args[*]} -- ${SKIP[*]:-}"
    ts=$SECONDS
    rc=0
    "$CARGO" test "${CARGO_FLAGS[@]}" "${args[@]}" -- ${SKIP[@]+"${SKIP[@]}"} 2>&1 | tee "$log" || rc=$?
    dt=$((SECONDS - ts))
    result=$(grep -E '^test result:' "$log" | tail -n 1 || true)
    [[ -n $result ]] || result="test result: (none: build or runner error)"
    if ((rc != 0)); then
        failures=$((failures + 1))
        SUMMARY+=("FAIL  $name (${dt}s): ${result#test result: }")
    else
        SUMMARY+=("ok    $name (${dt}s): ${result#test result: }")
    fi
done
T_TEST=$((SECONDS - t))

# ---------------------------------------------------------------------------------------------
# 4. Summary.
# ---------------------------------------------------------------------------------------------
phase "4/4 summary"
"$RUSTC" --version
echo "target $TARGET, qemu $(qemu-aarch64 --version | head -n 1 | awk '{print $3}'), QEMU_CPU=$QEMU_CPU"
for b in e2enav e2enav-ros2; do
    printf '%-12s %s, %s\n' "$b" "$(du -h "$BIN_DIR/$b" | cut -f1)" "$(file -b "$BIN_DIR/$b" | cut -d, -f1-2)"
done
printf '%s\n' "${SUMMARY[@]}"
echo "wall: install ${T_INSTALL}s, build ${T_BUILD}s, tests ${T_TEST}s, total $((SECONDS - T0))s"
if ((failures)); then
    echo "FAILED: $failures of ${#TESTS[@]} test binaries"
    exit 1
fi
echo "PASSED: all ${#TESTS[@]} test binaries"
