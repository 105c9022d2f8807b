"""JSON-lines files as the runtime and the simulator write them (telemetry, traces, episodes)."""
from __future__ import annotations

import json
from pathlib import Path


def read_jsonl(p: Path, error: type[Exception] = ValueError) -> list[dict]:
    """Every record of `p`; a file that cannot be read or parsed raises `error`, naming it."""
    try:
        return [json.loads(line) for line in Path(p).read_text().splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as e:
        raise error(f"{p}: cannot read it as JSON lines ({e})") from e
