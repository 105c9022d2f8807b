"""Serialise messages with the independent `rosbags` CDR serialiser (pure Python, no ROS).

Reads a JSON list of {"type": "pkg/msg/Type", "value": {...}} (field names as in the .msg
files), prints a JSON object {distro: [hex of the CDR bytes with the 4-byte header, ...]} for
the Humble and Jazzy type stores. Used by tests/cdr_bytes.rs.
"""
import json
import sys

import numpy as np
from rosbags.typesys import Stores, get_typestore


def build(ts, msgtype, value):
    cls = ts.types[msgtype]
    kwargs = {}
    for name, annotation in cls.__annotations__.items():
        if name.startswith("__") or annotation.startswith("ClassVar"):
            continue
        v = value[name]
        if annotation.startswith("np.ndarray"):
            dtype = annotation.split("np.dtype[np.")[1].split("]")[0]
            kwargs[name] = np.array(v, dtype=getattr(np, dtype))
        elif annotation.startswith("list["):
            inner = annotation[5:-1]
            kwargs[name] = [build(ts, inner.replace("__", "/"), x) for x in v] if "__" in inner else list(v)
        elif "__msg__" in annotation:
            kwargs[name] = build(ts, annotation.replace("__", "/"), v)
        else:
            kwargs[name] = v
    return cls(**kwargs)


def main():
    cases = json.load(open(sys.argv[1]))
    out = {}
    for distro, store in (("humble", Stores.ROS2_HUMBLE), ("jazzy", Stores.ROS2_JAZZY)):
        ts = get_typestore(store)
        out[distro] = [bytes(ts.serialize_cdr(build(ts, c["type"], c["value"]), c["type"])).hex() for c in cases]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
