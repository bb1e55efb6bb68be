"""Write a benchmark's tables into benchmarks/RESULTS.md, between its own markers."""

from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def replace_section(name, title, text, path=RESULTS):
    """Replace what lies between ``<!-- name:begin -->`` and ``<!-- name:end -->`` with ``text``;
    when the markers are missing, append them under a ``## title`` heading."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    old = path.read_text()
    block = f"{begin}\n{text}\n{end}"
    if begin in old and end in old:
        head, rest = old.split(begin, 1)
        new = head + block + rest.split(end, 1)[1]
    else:
        new = old.rstrip() + f"\n\n## {title}\n\n{block}\n"
    path.write_text(new)
