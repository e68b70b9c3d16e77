"""Write the wire's generated docs from zswarm.wire.schema: docs/wire.schema.json
and the message tables of docs/wire.md (between its "wire tables" markers).

    python tools/wire_docs.py        # rewrites both; tests/unit/test_wire_schema.py checks they are current
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from zswarm.wire import schema  # noqa: E402

BEGIN = "<!-- wire tables: begin (python tools/wire_docs.py) -->\n"
END = "<!-- wire tables: end -->"


def main() -> int:
    (ROOT / "docs" / "wire.schema.json").write_text(schema.wire_schema_text())
    doc_path = ROOT / "docs" / "wire.md"
    doc = doc_path.read_text()
    if BEGIN not in doc or END not in doc:
        print(f"{doc_path}: no wire tables markers", file=sys.stderr)
        return 1
    head, rest = doc.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    doc_path.write_text(head + BEGIN + schema.markdown() + END + tail)
    print(f"wrote docs/wire.schema.json and the tables of {doc_path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
