"""Write a command's printed tables into its block of a docs page.

Each table in the docs that a command prints sits between two marker comments, each on a
line of its own:

```
<!-- bench:feasibility:start -->
...
<!-- bench:feasibility:end -->
```

`write_block` replaces what lies between a named pair with the given text and a line naming
the command that wrote it and the date; the commands' `--docs` option (`python -m
apam_gym.reports.bench <name> --docs`, `python -m apam_gym.reports.membrane_report --docs`,
`python -m agents.compare --docs`) passes it what they printed, which `capture` records
while it still goes to stdout.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import shlex
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TextIO

__all__ = ["DOCS_OPTION", "MarkerError", "add_docs_option", "capture", "check_block", "command_line",
           "write_block"]

# The option every command that can write its tables into the docs takes.
DOCS_OPTION = "--docs"


class MarkerError(ValueError):
    """A page's marker pair is missing, duplicated or out of order."""


def _marker_lines(lines: Sequence[str], marker: str) -> list[int]:
    return [i for i, line in enumerate(lines) if line.strip() == marker]


def _block(path: Path, name: str) -> tuple[list[str], int, int]:
    """The lines of `path` and the indices of the block `name`'s start and end markers."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except OSError as error:
        raise MarkerError(f"{path}: cannot read the page for the block '{name}': {error}") from error
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    found = {marker: _marker_lines(lines, marker) for marker in (start, end)}
    for marker, where in found.items():
        if not where:
            raise MarkerError(f"{path}: no line '{marker}' (the block '{name}')")
        if len(where) > 1:
            raise MarkerError(f"{path}: '{marker}' on {len(where)} lines "
                              f"({', '.join(str(i + 1) for i in where)}); the block '{name}' needs one pair")
    (first,), (last,) = found[start], found[end]
    if last < first:
        raise MarkerError(f"{path}: '{end}' (line {last + 1}) comes before '{start}' (line {first + 1})")
    return lines, first, last


def check_block(path: str | Path, name: str) -> None:
    """Raise `MarkerError` as `write_block` would, before a long run rather than after it."""
    _block(Path(path), name)


def write_block(path: str | Path, name: str, text: str, command: str,
                date: datetime.date | None = None) -> None:
    """Replace the content between `<!-- name:start -->` and `<!-- name:end -->` in the
    Markdown file `path` with `text` and the line `*Written by `command` on date.*`
    (`date`: today), a blank line inside each marker; the markers and everything outside
    them stay as they are. Raises `MarkerError`, naming the file and the marker, unless
    each marker is on exactly one line of its own and the start comes first."""
    path = Path(path)
    lines, first, last = _block(path, name)
    written = f"*Written by `{command}` on {(date or datetime.date.today()).isoformat()}.*"
    text = text.strip("\n")
    body = f"\n{text}\n\n{written}\n\n" if text.strip() else f"\n{written}\n\n"
    newline = "\r\n" if lines[first].endswith("\r\n") else "\n"
    body = body.replace("\n", newline)
    path.write_text("".join(lines[:first + 1]) + body + "".join(lines[last:]), encoding="utf-8",
                    newline="")


def add_docs_option(parser, page: str) -> None:
    """Add `--docs [PAGE]` to an argparse parser: write the tables into `page` (default) or PAGE."""
    parser.add_argument(DOCS_OPTION, nargs="?", const=page, default=None, metavar="PAGE",
                        help=f"after printing, write the output into its marker block of PAGE (default {page})")


def command_line(prog: str, argv: Sequence[str] | None) -> str:
    """The command as run (`prog` and `argv`, default `sys.argv[1:]`) without `--docs` and
    its page: what printed the tables."""
    argv = list(sys.argv[1:] if argv is None else argv)
    kept, skip = [], False
    for i, arg in enumerate(argv):
        if skip:
            skip = False
            continue
        if arg == DOCS_OPTION:
            # its optional page: the next word, unless that is an option (or absent)
            skip = i + 1 < len(argv) and not argv[i + 1].startswith("-")
            continue
        if arg.startswith(DOCS_OPTION + "="):
            continue
        kept.append(arg)
    return " ".join([prog, *map(shlex.quote, kept)])


class _Tee:
    """Writes to `stream` and records what it wrote."""

    def __init__(self, stream: TextIO) -> None:
        self.stream, self.record = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.record.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()

    def getvalue(self) -> str:
        return self.record.getvalue()

    def __getattr__(self, name: str):
        return getattr(self.stream, name)


@contextlib.contextmanager
def capture(enabled: bool = True) -> Iterator[_Tee | None]:
    """While open, stdout still gets everything and the yielded object's `getvalue()` is
    what went to it; yields None (and changes nothing) if not `enabled`."""
    if not enabled:
        yield None
        return
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        yield tee
