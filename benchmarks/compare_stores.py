"""Whether two results stores hold the same records, field by field but ``elapsed_s``.

Run as ``python benchmarks/compare_stores.py STORE_A STORE_B``: prints the counts and the first
differing run ids; exit status 0 when every record of either store is in the other and equal.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

TIMING_KEYS = ("elapsed_s",)


def records(store: str) -> dict[str, dict]:
    """run_id -> record without its timing fields."""
    out = {}
    for line in (Path(store) / "runs.jsonl").read_text().splitlines():
        if line.strip():
            rec = {k: v for k, v in json.loads(line).items() if k not in TIMING_KEYS}
            out[rec["run_id"]] = rec
    return out


def main(argv=None) -> int:
    a_path, b_path = (argv if argv is not None else sys.argv[1:])[:2]
    a, b = records(a_path), records(b_path)
    same = [k for k in a if k in b and a[k] == b[k]]
    differ = [k for k in a if k in b and a[k] != b[k]]
    only = sorted(set(a) ^ set(b))
    print(f"records: {a_path} {len(a)}, {b_path} {len(b)}, identical but {', '.join(TIMING_KEYS)}: {len(same)}"
          + (f"; differing: {differ[:3]}" if differ else "") + (f"; in one store only: {only[:3]}" if only else ""))
    return 0 if len(same) == len(a) == len(b) else 1


if __name__ == "__main__":
    sys.exit(main())
