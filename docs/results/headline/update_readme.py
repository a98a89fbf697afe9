"""Copy the per-domain table of OUT_DOCS/tables.md (what merge.sh printed) into the README's headline block.

    python docs/results/headline/update_readme.py docs/results/headline-rope-2h/tables.md

The README block to replace is the first Markdown table after the paragraph that starts with
"**Evaluation of the 2-hour model (step 1457).**"; the rest of the README is left as it is.
"""

from __future__ import annotations

import sys
from pathlib import Path

ANCHOR = "**Evaluation of the 2-hour model (step 1457).**"


def first_table(lines: list[str], start: int) -> tuple[int, int]:
    i = next(k for k in range(start, len(lines)) if lines[k].startswith("| domain |"))
    j = i
    while j < len(lines) and lines[j].startswith("|"):
        j += 1
    return i, j


def main() -> None:
    tables = Path(sys.argv[1]).read_text().splitlines()
    readme = Path("README.md")
    lines = readme.read_text().splitlines()
    a = next(k for k, line in enumerate(lines) if line.startswith(ANCHOR))
    i, j = first_table(lines, a)
    ti, tj = first_table(tables, 0)
    lines[i:j] = tables[ti:tj]
    readme.write_text("\n".join(lines) + "\n")
    print(f"README.md: replaced lines {i + 1}-{j} with the {tj - ti}-line domain table of {sys.argv[1]}")


if __name__ == "__main__":
    main()
