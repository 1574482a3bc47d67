"""The commands' `--docs`: their printed tables written into their marker blocks of the docs
(apam_gym.reports.docs_tables)."""

from __future__ import annotations

import datetime
import re
import shutil
from pathlib import Path

import pytest

from apam_gym.reports import bench, membrane_report
from apam_gym.reports.docs_tables import MarkerError, check_block, command_line, write_block

ROOT = Path(__file__).resolve().parents[2]
DAY = datetime.date(2026, 12, 24)

PAGE = """# A page

Before the block.

<!-- bench:x:start -->

| old | table |
|---|---|
| 1 | 2 |

<!-- bench:x:end -->

After the block, `<!-- bench:x:start -->` quoted in the text.

<!-- other:start -->
kept
<!-- other:end -->
"""


def _block(text: str, name: str) -> str:
    return text.split(f"<!-- {name}:start -->\n", 1)[1].split(f"<!-- {name}:end -->", 1)[0]


def test_write_block_replaces_the_block_and_nothing_else(tmp_path):
    """The block holds the new text and the line naming the command and the date, a blank line
    inside each marker; the markers, the text around them, a marker quoted inside a line and
    another block are as they were."""
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    write_block(page, "bench:x", "\n| new | table |\n|---|---|\n| 3 | 4 |\n\n", "python -m x y", DAY)
    text = page.read_text()
    assert _block(text, "bench:x") == ("\n| new | table |\n|---|---|\n| 3 | 4 |\n\n"
                                       "*Written by `python -m x y` on 2026-12-24.*\n\n")
    old = _block(PAGE, "bench:x")
    assert text.replace(_block(text, "bench:x"), old) == PAGE


def test_write_block_twice_gives_the_same_page(tmp_path):
    """A second write of the same text leaves the page as the first left it (no blank lines or
    'Written by' lines pile up)."""
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    write_block(page, "bench:x", "| a |\n|---|\n| 1 |\n", "python -m x", DAY)
    once = page.read_text()
    write_block(page, "bench:x", "| a |\n|---|\n| 1 |\n", "python -m x", DAY)
    assert page.read_text() == once
    assert once.count("*Written by") == 1


@pytest.mark.parametrize(("edit", "says"), [
    (lambda page: page.replace("<!-- bench:x:start -->\n", ""), "no line '<!-- bench:x:start -->'"),
    (lambda page: page.replace("<!-- bench:x:end -->\n", ""), "no line '<!-- bench:x:end -->'"),
    (lambda page: page + "\n<!-- bench:x:start -->\n", "'<!-- bench:x:start -->' on 2 lines"),
    (lambda page: page + "\n<!-- bench:x:end -->\n", "'<!-- bench:x:end -->' on 2 lines"),
    (lambda page: page.replace("<!-- bench:x:start -->", "@").replace("<!-- bench:x:end -->", "<!-- bench:x:start -->")
     .replace("@", "<!-- bench:x:end -->"), "comes before"),
])
def test_a_missing_or_duplicated_marker_is_an_error_naming_the_file_and_the_marker(tmp_path, edit, says):
    """No guess at which pair was meant: the error names the page and the marker, and the page
    is left alone; check_block (run before a long bench) says the same."""
    page = tmp_path / "page.md"
    page.write_text(edit(PAGE))
    before = page.read_text()
    for call in (lambda: write_block(page, "bench:x", "| new |", "python -m x", DAY),
                 lambda: check_block(page, "bench:x")):
        with pytest.raises(MarkerError, match=re.escape(says)) as error:
            call()
        assert str(page) in str(error.value)
    assert page.read_text() == before


def test_a_block_whose_name_extends_another_is_its_own(tmp_path):
    """`compare` and `compare:tripod` on one page: writing one leaves the other."""
    page = tmp_path / "page.md"
    page.write_text("<!-- compare:start -->\na\n<!-- compare:end -->\n"
                    "<!-- compare:tripod:start -->\nb\n<!-- compare:tripod:end -->\n")
    write_block(page, "compare", "new", "python -m agents.compare", DAY)
    assert _block(page.read_text(), "compare:tripod") == "b\n"
    assert _block(page.read_text(), "compare").startswith("\nnew\n")


def test_the_written_line_names_the_command_without_its_docs_option():
    prog = "python -m apam_gym.reports.bench"
    assert command_line(prog, ["speed", "--docs"]) == f"{prog} speed"
    assert command_line(prog, ["reference", "--docs", "docs/x.md", "--scene", "single"]) == \
        f"{prog} reference --scene single"
    assert command_line(prog, ["accuracy", "--docs=docs/x.md", "--plot", "docs/accuracy.png"]) == \
        f"{prog} accuracy --plot docs/accuracy.png"
    assert command_line("python -m agents.compare", ["--docs", "--plots", ""]) == "python -m agents.compare --plots ''"


def test_every_commands_default_page_holds_its_block():
    """A renamed page or marker fails here, not after an hour of `bench accuracy`."""
    from agents import compare

    for command, page in bench.DOCS_PAGES.items():
        check_block(ROOT / page, f"bench:{command}")
    check_block(ROOT / membrane_report.DOCS_PAGE, "membrane")
    for env_id in ("apam_gym/Triangle-v0", "apam_gym/Single-v0", "apam_gym/Tripod-v0"):
        check_block(ROOT / compare.DOCS_PAGE, compare.docs_block(env_id))
    assert compare.docs_block("apam_gym/Tripod-v0") == "compare:tripod"
    assert compare.docs_block("apam_gym/Triangle-v0") == "compare"


def test_bench_regularisation_docs_writes_exactly_what_it_printed(tmp_path, capsys):
    """`bench regularisation --docs PAGE` (about a second) on a copy of its page: stdout is the
    table, and the block is that text and the command's line; the rest of the page is as it
    was."""
    page = tmp_path / "numerics.md"
    shutil.copy(ROOT / bench.DOCS_PAGES["regularisation"], page)
    original = page.read_text()
    bench.main(["regularisation", "--docs", str(page)])
    printed = capsys.readouterr().out
    assert printed.startswith("taut_length") and "| p_in (kPa) |" in printed
    text = page.read_text()
    today = datetime.date.today().isoformat()
    assert _block(text, "bench:regularisation") == (
        f"\n{printed.strip()}\n\n*Written by `python -m apam_gym.reports.bench regularisation` on {today}.*\n\n")
    assert text.replace(_block(text, "bench:regularisation"), _block(original, "bench:regularisation")) == original


def test_compare_docs_writes_the_tripods_tables_to_its_own_block(tmp_path, capsys):
    """`agents.compare --docs` on two ids, one episode each (a few seconds): the tripod's
    tables, as printed, in `compare:tripod`, the other id's in `compare`; stdout is both, in
    the order run."""
    from agents import compare

    page = tmp_path / "controllers.md"
    shutil.copy(ROOT / compare.DOCS_PAGE, page)
    argv = ["--env", "apam_gym/Single-v0", "--env", "apam_gym/Tripod-v0", "--episodes", "1",
            "--conditions", "nominal", "--no-true-model", "--no-demonstration", "--plots", "", "--quiet"]
    compare.main([*argv, "--docs", str(page)])
    printed = capsys.readouterr().out
    split = printed.index("| inverse on `apam_gym/Tripod-v0`")
    single, tripod = printed[:split], printed[split:]
    assert "Single-v0" in single and "Tripod-v0" not in single and "Single-v0" not in tripod
    text = page.read_text()
    written = (f"*Written by `python -m agents.compare {' '.join(argv[:-3])} --plots '' --quiet` "
               f"on {datetime.date.today().isoformat()}.*")
    assert _block(text, "compare") == f"\n{single.strip()}\n\n{written}\n\n"
    assert _block(text, "compare:tripod") == f"\n{tripod.strip()}\n\n{written}\n\n"
