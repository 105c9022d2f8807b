"""Use the e2enav wire contract from Python (the `iceoryx2` package from PyPI).

Publishes one scan, odometry and a goal on a robot namespace, wakes the runtime through the
`scan_ready` event, and prints the velocity command that comes back. Start the runtime first:

    cargo run --release -- run --namespace robot0 --clock lockstep &
    pip install iceoryx2==0.10.0
    python tests/python/publish_scan.py --namespace robot0

The ctypes structures mirror `src/wire.rs` field by field; `type_name()` returns the pinned
iceoryx2 type name, and every service is opened with the same settings as `wire::open_topic`.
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
                ("v", ctypes.c_double), ("w", ctypes.c_double), ("status", ctypes.c_uint32), ("_reserved", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "e2enav::VelocityCommand/v1"


STATUS = ["policy", "limited", "aligning", "goal_reached", "collision_stop", "stale", "non_finite", "no_goal",
          "bad_input", "shutdown", "expert"]
HISTORY = {"scan": 0, "odom": 0, "goal": 1, "cmd_vel": 0}


def topic(node, ns, suffix, t):
    h = HISTORY[suffix]
    return (node.service_builder(iox2.ServiceName.new(f"{ns}/{suffix}")).publish_subscribe(t)
            .history_size(h).subscriber_max_buffer_size(max(1, h)).enable_safe_overflow(True)
            .max_publishers(4).max_subscribers(8).open_or_create())


def event(node, ns, suffix):
    return node.service_builder(iox2.ServiceName.new(f"{ns}/{suffix}")).event().max_notifiers(4).max_listeners(4).open_or_create()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--namespace", default="robot0")
    ap.add_argument("--timeout", type=float, default=5.0)
    a = ap.parse_args()
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    scan_pub = topic(node, a.namespace, "scan", LaserScan).publisher_builder().create()
    odom_pub = topic(node, a.namespace, "odom", Odometry).publisher_builder().create()
    goal_pub = topic(node, a.namespace, "goal", Goal).publisher_builder().create()
    cmd_sub = topic(node, a.namespace, "cmd_vel", VelocityCommand).subscriber_builder().create()
    scan_ready = event(node, a.namespace, "scan_ready").notifier_builder().create()

    # A 4 × 4 m room seen from its centre, facing +x; the goal 1.5 m ahead and 0.5 m left.
    stamp = 1_000_000_000
    ranges = (ctypes.c_float * BEAMS)(*[min(2.0 / max(abs(math.cos(math.radians(i))), abs(math.sin(math.radians(i)))), 3.5)
                                         for i in range(BEAMS)])
    goal_pub.loan_uninit().write_payload(Goal(stamp_ns=stamp, id=1, x=1.5, y=0.5, theta=0.0)).send()
    for seq in range(1, 4):
        odom_pub.loan_uninit().write_payload(Odometry(stamp_ns=stamp, seq=seq)).send()
        scan = LaserScan(stamp_ns=stamp, seq=seq, angle_min=0.0, angle_increment=2 * math.pi / BEAMS, range_min=0.12,
                         range_max=3.5, scan_time=0.2, beam_count=BEAMS, ranges=ranges)
        scan_pub.loan_uninit().write_payload(scan).send()
        scan_ready.notify()
        until = time.time() + a.timeout
        while time.time() < until:
            sample = cmd_sub.receive()
            if sample is not None:
                c = sample.payload().contents
                if c.scan_seq == seq:
                    print(f"scan {seq}: v = {c.v:.3f} m/s, w = {c.w:.3f} rad/s, status {STATUS[c.status] if c.status < len(STATUS) else c.status}")
                    break
            time.sleep(0.005)
        else:
            raise SystemExit(f"no command answered scan {seq} within {a.timeout} s (is `e2enav run --namespace {a.namespace} --clock lockstep` running?)")
        stamp += 200_000_000


if __name__ == "__main__":
    main()
