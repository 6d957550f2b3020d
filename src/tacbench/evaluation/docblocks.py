"""Generated blocks in Markdown documents: the text between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->`` is a report's output, written (or checked) by one command, so that a
document quotes exactly what the committed result files give (README.md and
benchmarks/RESULTS.md: ``tacbench table2 report --write``, ``tacbench report --write``)."""

from __future__ import annotations

from pathlib import Path


def fill_blocks(files: list[str | Path], made: dict[str, str], command: str, check: bool = False) -> list[str]:
    """Fill (or, with ``check``, verify) the blocks named in ``made`` (NAME -> body) in each of
    ``files``; ``command`` is named in the problems found. Returns the problems (check) or the
    blocks written (``"FILE: NAME"``). A file with none of the blocks, or with a begin marker
    and no end marker, is an error."""
    out: list[str] = []
    problems: list[str] = []
    for f in map(Path, files):
        text = f.read_text()
        new, found = text, 0
        for name, body in made.items():
            begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
            if begin not in new:
                continue
            if end not in new:
                raise ValueError(f"{f} has {begin} but no {end}")
            found += 1
            i, j = new.index(begin) + len(begin), new.index(end)
            new = new[:i] + "\n" + body + new[j:]
            out.append(f"{f}: {name}")
        if not found:
            raise ValueError(f"{f} has no generated block ({', '.join(f'<!-- {n}:begin -->' for n in made)})")
        if not check:
            f.write_text(new)
        elif new != text:
            problems.append(f"{f} differs from `{command}`: run `{command} --write {f}`")
    return problems if check else out
