"""A ROS 2 robot played by an independent DDS implementation (Eclipse Cyclone DDS, PyPI
`cyclonedds`), for tests/interop.rs. No ROS installation: the ROS 2 types are declared here with
their DDS type names, on the DDS topics ROS 2 uses (`rt/<name>`).

Runs inside the network namespace the test created. Starts the runtime (`e2enav run`) and the
bridge (`e2enav-ros2 robot`) as children, then plays a TurtleBot3-like robot in real time: a
720-beam lidar (RPLIDAR-like, from -pi, 0.15-12 m, mounted 32 mm behind the centre) ray-cast
over a walled room, odometry integrated from the /cmd_vel it receives (unicycle; a 0.5 s command
timeout like the base's), map -> odom on /tf, a goal in the map frame on /goal_pose. Reads
/diagnostics. Prints one JSON line with the result; exits 0 when the scenario's checks pass.
"""
import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header
    angle_min: float32
    angle_max: float32
    angle_increment: float32
    time_increment: float32
    scan_time: float32
    range_min: float32
    range_max: float32
    ranges: sequence[float32]
    intensities: sequence[float32]


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


def yaw_q(yaw):
    return Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def stamp():
    t = time.time()
    return Time(int(t), int((t % 1) * 1e9))


def compose(a, b):
    """a ∘ b for planar poses (x, y, yaw)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


# The scene, in the odom frame: a 4.6 x 3 m room and a box off the straight path.
WALLS = [((-1.0, -1.5), (3.6, -1.5)), ((3.6, -1.5), (3.6, 1.5)), ((3.6, 1.5), (-1.0, 1.5)), ((-1.0, 1.5), (-1.0, -1.5))]
BOX = [(1.0, -1.0), (1.4, -1.0), (1.4, -0.7), (1.0, -0.7)]
SEGMENTS = WALLS + [(BOX[i], BOX[(i + 1) % 4]) for i in range(4)]
SEG = np.array([[a[0], a[1], b[0], b[1]] for a, b in SEGMENTS])
ROBOT_RADIUS = 0.105

BEAMS = 720
ANGLE_MIN = -math.pi
INC = 2 * math.pi / BEAMS
RANGE_MIN, RANGE_MAX = 0.15, 12.0


def raycast(px, py, yaw0):
    """Ranges of a lidar at (px, py) heading yaw0 against SEGMENTS (inf where nothing is hit)."""
    ang = yaw0 + ANGLE_MIN + INC * np.arange(BEAMS)
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    ax, ay, bx, by = SEG[:, 0], SEG[:, 1], SEG[:, 2], SEG[:, 3]
    ex, ey = bx - ax, by - ay
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((ax - px) * ey - (ay - py) * ex) / den
        u = ((ax - px) * dy - (ay - py) * dx) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    return np.where((r >= RANGE_MIN) & (r <= RANGE_MAX), r, np.inf).astype(np.float32)


def clearance(x, y):
    best = math.inf
    for (ax, ay), (bx, by) in SEGMENTS:
        ex, ey = bx - ax, by - ay
        t = max(0.0, min(1.0, ((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey)))
        best = min(best, math.hypot(x - ax - t * ex, y - ay - t * ey))
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", required=True, choices=["reach_goal", "silent", "bad_scan", "qos_mismatch", "bridge_restart"])
    ap.add_argument("--bridge", required=True)
    ap.add_argument("--bridge-config", required=True)
    ap.add_argument("--runtime", required=True)
    ap.add_argument("--runtime-config", required=True)
    ap.add_argument("--namespace", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--domain", type=int, default=30)
    ap.add_argument("--lidar-x", type=float, default=-0.032)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--cmd-vel", choices=["twist", "twist_stamped"], default="twist", help="the base's command type (Humble: Twist, Jazzy: TwistStamped)")
    a = ap.parse_args()

    env = dict(os.environ, ROS_DOMAIN_ID=str(a.domain))
    runtime_log = open(os.path.join(a.out, "runtime.log"), "w")
    bridge_log_path = os.path.join(a.out, "bridge.log")
    bridge_log = open(bridge_log_path, "w")
    children = [
        subprocess.Popen([a.runtime, "run", "--config", a.runtime_config, "--namespace", a.namespace], stdout=runtime_log, stderr=subprocess.STDOUT, env=env),
        subprocess.Popen([a.bridge, "robot", "--config", a.bridge_config, "--namespace", a.namespace], stdout=bridge_log, stderr=subprocess.STDOUT, env=env),
    ]
    # bridge_restart: how to start the bridge again after it was killed.
    a.start_bridge = lambda: subprocess.Popen([a.bridge, "robot", "--config", a.bridge_config, "--namespace", a.namespace], stdout=bridge_log, stderr=subprocess.STDOUT, env=env)
    result = {"scenario": a.scenario, "ok": False}
    try:
        run(a, result, children)
    except Exception as e:  # reported, never swallowed: the test fails with it
        result["error"] = repr(e)
    finally:
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGINT)
        for c in children:
            try:
                c.wait(timeout=10)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()
        result["exit_codes"] = [c.returncode for c in children]
        bridge_log.close()
        result["bridge_log_tail"] = open(bridge_log_path).read()[-3000:]
    print(json.dumps(result), flush=True)
    sys.exit(0 if result["ok"] else 1)


def run(a, result, children):
    dp = DomainParticipant(a.domain)
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
    reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
    scan_w = DataWriter(dp, Topic(dp, "rt/scan", LaserScan), qos=best_effort)
    odom_qos = best_effort if a.scenario == "qos_mismatch" else reliable
    odom_w = DataWriter(dp, Topic(dp, "rt/odom", Odometry), qos=odom_qos)
    goal_w = DataWriter(dp, Topic(dp, "rt/goal_pose", PoseStamped), qos=reliable)
    tf_w = DataWriter(dp, Topic(dp, "rt/tf", TFMessage), qos=reliable)
    stamped = a.cmd_vel == "twist_stamped"
    cmd_r = DataReader(dp, Topic(dp, "rt/cmd_vel", TwistStamped if stamped else Twist), qos=reliable)
    diag_r = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable)

    # map -> odom (localisation's correction) and the goal, given in the map frame.
    map_odom = (0.5, -0.3, 0.2)
    goal_odom = (1.8, 0.4, 0.0)
    goal_map = compose(map_odom, goal_odom)
    goal_msg = PoseStamped(Header(stamp(), "map"), Pose(Point(goal_map[0], goal_map[1], 0.0), yaw_q(goal_map[2])))

    x, y, th = 0.0, 0.0, 0.0
    v = w = 0.0
    cmd = (0.0, 0.0)
    cmd_time = -1.0
    dt = 0.02
    t0 = time.monotonic()
    tick = 0
    cmds = []  # (t, v, w)
    diag = {}
    diag_log = []
    silent_since = None
    min_clearance = math.inf
    moved = 0.0
    scans_sent = 0
    data_since = None
    killed_at = restarted_at = None
    moved_at_kill = 0.0
    while True:
        now = time.monotonic() - t0
        if now > a.time_limit:
            result["reason"] = "time limit"
            break
        if a.scenario == "bridge_restart":
            if killed_at is None and moved > 0.2:
                children[1].kill()  # SIGKILL: no zero command on the way out
                children[1].wait()
                killed_at = now
                moved_at_kill = moved
                result["killed_at"] = round(now, 2)
            elif killed_at is not None and restarted_at is None and now - killed_at > 2.0:
                # The base's own command timeout (0.5 s) stopped the robot meanwhile.
                result["moved_while_dead"] = round(moved - moved_at_kill, 3)
                result["cmds_while_dead"] = len([c for c in cmds if c[0] > killed_at])
                children[1] = a.start_bridge()
                restarted_at = now
            elif restarted_at is not None and status == "goal_reached" and now - restarted_at > 1.0 and math.hypot(x - goal_odom[0], y - goal_odom[1]) < 0.3:
                # Moved at most 0.5 s of commands (0.11 m) after the kill, none while dead.
                ok = result["moved_while_dead"] < 0.12 and result["cmds_while_dead"] == 0
                result.update(ok=ok, reason="stopped while the bridge was dead, reached the goal after its restart")
                break
        bridge_dead_on_purpose = killed_at is not None and restarted_at is None
        if any(c.poll() is not None for i, c in enumerate(children) if not (i == 1 and bridge_dead_on_purpose)):
            result["reason"] = f"a child exited early: {[c.poll() for c in children]}"
            break
        for c in cmd_r.take(N=50):
            if stamped:
                result["cmd_frame"] = c.header.frame_id
                c = c.twist
            cmd = (c.linear.x, c.angular.z)
            cmd_time = now
            cmds.append((round(now, 3), c.linear.x, c.angular.z))
        for d in diag_r.take(N=10):
            if d.status:
                diag = {kv.key: kv.value for kv in d.status[0].values}
                diag["_message"] = d.status[0].message
                diag["_level"] = d.status[0].level
                diag_log.append((round(now, 2), diag.get("command_status")))
        # The base: unicycle, commands older than 0.5 s stop it.
        v, w = cmd if (cmd_time >= 0 and now - cmd_time < 0.5) else (0.0, 0.0)
        nx, ny = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt
        moved += math.hypot(nx - x, ny - y)
        x, y, th = nx, ny, th + w * dt
        min_clearance = min(min_clearance, clearance(x, y))
        if min_clearance < ROBOT_RADIUS:
            result["reason"] = f"collision at ({x:.3f}, {y:.3f})"
            break
        silent = silent_since is not None
        if not silent:
            if tick % 2 == 0:  # odometry at 25 Hz
                cov = [0.0] * 36
                odom_w.write(Odometry(Header(stamp(), "odom"), "base_footprint", PoseWithCovariance(Pose(Point(x, y, 0.0), yaw_q(th)), cov), TwistWithCovariance(Twist(Vector3(v, 0, 0), Vector3(0, 0, w)), cov)))
            if tick % 5 == 0:  # map -> odom at 10 Hz
                tf_w.write(TFMessage([TransformStamped(Header(stamp(), "map"), "odom", Transform(Vector3(map_odom[0], map_odom[1], 0.0), yaw_q(map_odom[2])))]))
            if tick % 50 == 0:  # the same goal message once a second (same stamp: the same goal)
                goal_w.write(goal_msg)
            if tick % 10 == 0:  # the lidar at 5 Hz
                lx, ly = x + a.lidar_x * math.cos(th), y + a.lidar_x * math.sin(th)
                ranges = raycast(lx, ly, th)
                scans_sent += 1
                angle_max = ANGLE_MIN + INC * (BEAMS - 1)
                if a.scenario == "bad_scan":
                    if scans_sent % 2 == 0:
                        ranges[::24] = np.nan  # 30 NaN beams: adapted, counted
                    if scans_sent % 5 == 0:
                        ranges = ranges[:700]  # wrong layout: refused, counted
                scan_w.write(LaserScan(Header(stamp(), "base_scan"), ANGLE_MIN, angle_max, INC, 0.0, 0.2, RANGE_MIN, RANGE_MAX, ranges.tolist(), []))
        tick += 1
        dist = math.hypot(x - goal_odom[0], y - goal_odom[1])
        status = diag.get("command_status")
        if a.scenario == "reach_goal" and status == "goal_reached" and dist < 0.3:
            result.update(ok=True, reason="goal reached")
            break
        if a.scenario == "silent":
            if silent_since is None and moved > 0.2:
                silent_since = now
                result["silent_at"] = round(now, 2)
            if silent_since is not None:
                after = [c for c in cmds if c[0] > silent_since]
                zero_after = next((c for c in after if c[1] == 0.0 and c[2] == 0.0), None)
                if zero_after and status == "stale" and now - silent_since > 1.5:
                    nonzero_late = [c for c in after if c[0] > zero_after[0] and (c[1] != 0.0 or c[2] != 0.0)]
                    result.update(ok=not nonzero_late, reason="stale zero commands after the ROS side went silent", first_zero_after_s=round(zero_after[0] - silent_since, 3), nonzero_after_zero=len(nonzero_late))
                    break
        if data_since is None and int(diag.get("scans_in", "0")) > 0:
            data_since = now  # DDS discovery done: scans reach the bridge
            result["data_after_s"] = round(now, 2)
        if a.scenario == "bad_scan" and data_since is not None and now - data_since > 8.0:
            refused = int(diag.get("scans_refused", "0"))
            invalid = int(diag.get("scan_invalid_values", "0"))
            result.update(refused=refused, invalid_values=invalid, moved=round(moved, 3), ok=refused >= 3 and invalid >= 30 * 3 and moved > 0.1, reason="bad scans counted, the robot still drove")
            break
        if a.scenario == "qos_mismatch" and data_since is not None and now - data_since > 3.0:
            # Scans and the goal flow, odometry cannot: the runtime must not drive.
            log = open(os.path.join(a.out, "bridge.log")).read()
            mismatches = int(diag.get("qos_mismatches", "0"))
            result.update(ok="QoS mismatch" in log and mismatches >= 1 and diag.get("odom_in") == "0", reason="QoS mismatch logged and counted", status=status, moved=round(moved, 3))
            break
        time.sleep(max(0.0, t0 + (tick * dt) - time.monotonic()))
    result.update(t=round(time.monotonic() - t0, 2), pose=[round(x, 3), round(y, 3), round(th, 3)], goal_odom=goal_odom, min_clearance=round(min_clearance, 3), commands=len(cmds), diagnostics=diag, status_changes=[s for i, s in enumerate(diag_log) if i == 0 or s[1] != diag_log[i - 1][1]][:30])


if __name__ == "__main__":
    main()
