"""Write docs/parameters.md from haps_model.schema (after `. scripts/bootstrap.sh`):

python scripts/parameters_doc.py            # regenerate
python scripts/parameters_doc.py --check    # exit 1 if the file is stale
"""

from __future__ import annotations

import sys
from pathlib import Path

from haps_model import schema

DOC = Path(__file__).resolve().parent.parent / "docs" / "parameters.md"


def main(argv: list[str]) -> int:
    text = schema.markdown()
    if "--check" in argv:
        stale = not DOC.exists() or DOC.read_text() != text
        print(f"{DOC}: {'stale, run: ' + schema.REGENERATE if stale else 'up to date'}")
        return int(stale)
    DOC.write_text(text)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
