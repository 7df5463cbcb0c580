"""Write (or check) the JSON Schema files of every message: `python -m velkin.schemas.generate`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from velkin.schemas import all_messages, json_schema_text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--check", action="store_true", help="fail if a file differs, write nothing"
    )
    args = parser.parse_args()
    folder = Path(__file__).resolve().parent / "json"
    folder.mkdir(exist_ok=True)
    stale = []
    wanted = {f"{m.__name__}.json": json_schema_text(m) for m in all_messages()}
    for name, text in wanted.items():
        path = folder / name
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            stale.append(name)
            if not args.check:
                path.write_text(text, encoding="utf-8")
    extra = sorted(p.name for p in folder.glob("*.json") if p.name not in wanted)
    for name in extra:
        if not args.check:
            (folder / name).unlink()
    changed = stale + extra
    verb = "differ" if args.check else "written"
    print(f"{len(changed)} of {len(wanted)} schema files {verb}: {', '.join(changed) or 'none'}")
    return 1 if args.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
