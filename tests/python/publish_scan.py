"""A complete e2enav client in Python (the `iceoryx2` package from PyPI), written from the
README's "Wire contract" section.

Publishes odometry, a goal and a scan on a robot namespace, wakes the runtime through the
`scan_ready` event, waits on `cmd_ready` and prints the velocity command that answers each scan.
The runtime may start before or after this script:

    cargo run --release -- run --namespace robot0 --clock lockstep &
    pip install iceoryx2==0.10.0
    python tests/python/publish_scan.py --namespace robot0

What it does, as the contract asks:
- the ctypes structures mirror `src/wire.rs` field by field; `type_name()` returns the pinned
  iceoryx2 type name;
- services are opened as they exist (whoever came first created them) and created with the
  contract's settings only when they do not exist yet;
- the goal is sent once; afterwards the goal publisher calls `update_connections()` before
  every scan and while it waits, so a runtime that subscribes later still receives it (iceoryx2
  hands a topic's history to a late subscriber only on the publisher's next send or
  `update_connections()`);
- after each scan it notifies `scan_ready`, then waits on `cmd_ready` for the command whose
  `scan_seq` is the scan's `seq`; a scan nobody answered within 200 ms is published again (a
  runtime that was not there yet has missed it: scans keep no history).
"""
import argparse
import ctypes
import math
import time

import iceoryx2 as iox2

BEAMS = 360


class LaserScan(ctypes.Structure):
    _fields_ = [("stamp_ns", ctypes.c_uint64), ("seq", ctypes.c_uint64), ("angle_min", ctypes.c_float),
                ("angle_increment", ctypes.c_float), ("range_min", ctypes.c_float), ("range_max", ctypes.c_float),
                ("scan_time", ctypes.c_float), ("beam_count", ctypes.c_uint32), ("ranges", ctypes.c_float * BEAMS)]

    @staticmethod
    def type_name() -> str:
        return "e2enav::LaserScan/v1"


class Odometry(ctypes.Structure):
    _fields_ = [("stamp_ns", ctypes.c_uint64), ("seq", ctypes.c_uint64), ("x", ctypes.c_double), ("y", ctypes.c_double),
                ("theta", ctypes.c_double), ("v", ctypes.c_double), ("w", ctypes.c_double)]

    @staticmethod
    def type_name() -> str:
        return "e2enav::Odometry/v1"


class Goal(ctypes.Structure):
    _fields_ = [("stamp_ns", ctypes.c_uint64), ("id", ctypes.c_uint64), ("x", ctypes.c_double), ("y", ctypes.c_double),
                ("theta", ctypes.c_double)]

    @staticmethod
    def type_name() -> str:
        return "e2enav::Goal/v1"


class VelocityCommand(ctypes.Structure):
    _fields_ = [("stamp_ns", ctypes.c_uint64), ("seq", ctypes.c_uint64), ("scan_seq", ctypes.c_uint64),
                ("v", ctypes.c_double), ("w", ctypes.c_double), ("status", ctypes.c_uint32), ("changed_by", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "e2enav::VelocityCommand/v2"


# The layouts of the README's table (sizes and offsets): refuse to run with a wrong mirror.
for _t, _size, _offsets in [(LaserScan, 1480, [0, 8, 16, 20, 24, 28, 32, 36, 40]), (Odometry, 56, [0, 8, 16, 24, 32, 40, 48]),
                            (Goal, 40, [0, 8, 16, 24, 32]), (VelocityCommand, 48, [0, 8, 16, 24, 32, 40, 44])]:
    assert ctypes.sizeof(_t) == _size and [getattr(_t, f[0]).offset for f in _t._fields_] == _offsets, _t

STATUS = ["policy", "limited", "aligning", "goal_reached", "collision_stop", "stale", "non_finite", "no_goal",
          "bad_input", "shutdown", "expert", "escape", "fault", "ttc_stop", "failed", "backing_up", "rotating_to_path"]
# The contract's settings (README, "Services and their settings"), used when this script is first.
HISTORY = {"scan": 0, "odom": 0, "goal": 1, "cmd_vel": 0}
MAX_PUBLISHERS, MAX_SUBSCRIBERS, MAX_NOTIFIERS, MAX_LISTENERS = 4, 8, 4, 4
RACE_ERRORS = ("AlreadyExists", "IsBeingCreatedByAnotherInstance", "HangsInCreation", "IsMarkedForDestruction")


def open_or_create(name, open_service, create_service):
    """Open the service as it exists; create it only when it does not exist (retry lost races)."""
    for _ in range(50):
        try:
            return open_service()
        except iox2.PublishSubscribeOpenError as e:
            if e.args[0] not in ("DoesNotExist",) + RACE_ERRORS:
                raise SystemExit(f"cannot open service {name!r}: {e.args[0]}")
        except iox2.EventOpenError as e:
            if e.args[0] not in ("DoesNotExist",) + RACE_ERRORS:
                raise SystemExit(f"cannot open service {name!r}: {e.args[0]}")
        try:
            return create_service()
        except (iox2.PublishSubscribeCreateError, iox2.EventCreateError) as e:
            if e.args[0] not in RACE_ERRORS:
                raise SystemExit(f"cannot create service {name!r}: {e.args[0]}")
        time.sleep(0.02)
    raise SystemExit(f"service {name!r} was created or removed by another process during every attempt")


def topic(node, ns, suffix, t):
    name = f"{ns}/{suffix}"
    h = HISTORY[suffix]

    def builder():
        return node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(t)

    service = open_or_create(name, lambda: builder().open(),
                             lambda: builder().history_size(h).subscriber_max_buffer_size(max(1, h)).enable_safe_overflow(True)
                             .max_publishers(MAX_PUBLISHERS).max_subscribers(MAX_SUBSCRIBERS).create())
    cfg = service.static_config
    if cfg.history_size < h:
        raise SystemExit(f"service {name!r} exists with history_size = {cfg.history_size}, but the contract needs at least {h}")
    if not cfg.has_safe_overflow:
        raise SystemExit(f"service {name!r} exists with enable_safe_overflow = false, but the contract needs true")
    return service


def event(node, ns, suffix):
    name = f"{ns}/{suffix}"

    def builder():
        return node.service_builder(iox2.ServiceName.new(name)).event()

    return open_or_create(name, lambda: builder().open(),
                          lambda: builder().max_notifiers(MAX_NOTIFIERS).max_listeners(MAX_LISTENERS).create())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", default="robot0")
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the command answering a scan")
    ap.add_argument("--scans", type=int, default=3)
    a = ap.parse_args()
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    ns = a.namespace
    odom_pub = topic(node, ns, "odom", Odometry).publisher_builder().create()
    goal_pub = topic(node, ns, "goal", Goal).publisher_builder().create()
    scan_pub = topic(node, ns, "scan", LaserScan).publisher_builder().create()
    cmd_sub = topic(node, ns, "cmd_vel", VelocityCommand).subscriber_builder().create()
    scan_ready = event(node, ns, "scan_ready").notifier_builder().create()
    cmd_ready = event(node, ns, "cmd_ready").listener_builder().create()

    # A 4 × 4 m room seen from its centre, facing +x; the goal 1.5 m ahead and 0.5 m left.
    # Stamps on a simulated clock (the runtime runs with --clock lockstep): 200 ms per scan.
    stamp = 1_000_000_000
    ranges = (ctypes.c_float * BEAMS)(*[min(2.0 / max(abs(math.cos(math.radians(i))), abs(math.sin(math.radians(i)))), 3.5)
                                         for i in range(BEAMS)])
    # The goal is sent once; update_connections() below hands it to late subscribers.
    goal_pub.loan_uninit().write_payload(Goal(stamp_ns=stamp, id=1, x=1.5, y=0.5, theta=0.0)).send()

    def publish(seq):
        odom_pub.loan_uninit().write_payload(Odometry(stamp_ns=stamp, seq=seq)).send()
        goal_pub.update_connections()
        scan = LaserScan(stamp_ns=stamp, seq=seq, angle_min=0.0, angle_increment=2 * math.pi / BEAMS, range_min=0.12,
                         range_max=3.5, scan_time=0.2, beam_count=BEAMS, ranges=ranges)
        scan_pub.loan_uninit().write_payload(scan).send()
        scan_ready.notify()

    for seq in range(1, a.scans + 1):
        publish(seq)
        sent = time.monotonic()
        until = sent + a.timeout
        republish = sent + 0.2
        answer = None
        while answer is None:
            now = time.monotonic()
            if now >= until:
                raise SystemExit(f"no command answered scan {seq} within {a.timeout} s (is `e2enav run --namespace {ns} --clock lockstep` running?)")
            if now >= republish:
                # Nobody answered: a runtime that starts now has missed the scan. Send it again.
                publish(seq)
                republish = now + 0.2
            cmd_ready.timed_wait(iox2.Duration.from_secs_f64(max(0.001, min(republish, until) - now)))
            while True:
                sample = cmd_sub.receive()
                if sample is None:
                    break
                c = sample.payload().contents
                if c.scan_seq == seq and answer is None:
                    answer = (c.v, c.w, c.status)
        v, w, status = answer
        name = STATUS[status] if status < len(STATUS) else str(status)
        print(f"scan {seq}: v = {v:.3f} m/s, w = {w:.3f} rad/s, status {name}, answered after {1e3 * (time.monotonic() - sent):.1f} ms")
        stamp += 200_000_000


if __name__ == "__main__":
    main()
