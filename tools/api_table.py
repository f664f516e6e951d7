"""Regenerate the Arguments table of docs/api.md from ``fftenv.keywords.ENV_PARAMETERS``.

    python tools/api_table.py            # rewrites docs/api.md between its BEGIN/END markers
    python tools/api_table.py --check    # exit 1 if docs/api.md is not current

tests/env/test_env_models.py checks that the committed docs/api.md is current.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fftenv.keywords import arguments_table  # noqa: E402

API_MD = ROOT / "docs" / "api.md"
_BLOCK = re.compile(r"(<!-- BEGIN arguments table[^\n]*-->\n)(.*?)(<!-- END arguments table -->)", re.S)


def render(text: str) -> str:
    """``text`` (docs/api.md) with the generated table between the markers."""
    if not _BLOCK.search(text):
        raise ValueError("docs/api.md: no <!-- BEGIN arguments table --> ... <!-- END arguments table --> block")
    return _BLOCK.sub(lambda m: m.group(1) + arguments_table() + "\n" + m.group(3), text, count=1)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = API_MD.read_text(encoding="utf-8")
    new = render(text)
    if "--check" in argv:
        if new != text:
            print("docs/api.md: the Arguments table is out of date; run python tools/api_table.py", file=sys.stderr)
            return 1
        return 0
    API_MD.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
