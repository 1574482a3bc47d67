"""``python -m apam_gym.reports.membrane_report``: the circular-arc APAM model against the
membrane BVP (paper eq. 6, ``apam_gym.model.membrane``) and its tabulation
(``MembraneApam``): inner volume, error and run time, printed as Markdown; ``--docs [PAGE]``
writes it into the block ``membrane`` of ``docs/model.md`` (or PAGE) too.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence

import numpy as np

from apam_gym.model.actuator import Apam
from apam_gym.model.membrane import DEFAULT_SAMPLES, MIN_SAMPLES, MembraneApam, solve_membrane
from apam_gym.reports.docs_tables import add_docs_option, check_block, command_line, write_block

__all__ = ["main", "report"]

# The page whose block `membrane` holds the report (`--docs`).
DOCS_PAGE = "docs/model.md"


def _time_per_call(call: Callable[[], object], repeats: int, number: int) -> float:
    """Min over repeats of the mean time of one call (s), after one warm-up call."""
    call()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            call()
        best = min(best, (time.perf_counter() - start) / number)
    return float(best)


def _format_time(seconds: float) -> str:
    return f"{seconds * 1e3:.1f} ms" if seconds >= 1e-3 else f"{seconds * 1e6:.1f} µs"


def report(*, radius: float = 0.0254, membrane_length: float = 0.0381, lengths: int = 10,
           samples: int = DEFAULT_SAMPLES, repeats: int = 3) -> str:
    """The Markdown report of ``python -m apam_gym.reports.membrane_report`` (see ``main``)."""
    R, L0 = float(radius), float(membrane_length)
    arc = Apam(radius=R, membrane_length=L0)
    model = MembraneApam(radius=R, membrane_length=L0, samples=samples)
    table = model.table  # built here (or earlier in this process, then cached)
    l1 = 2 * L0 / np.pi
    cells = np.linspace(l1 + 0.001 * L0, 0.995 * L0, lengths)
    cm, cm3 = 1e2, 1e6
    lines = [
        f"Inner-chamber volume of one cell, R = {R * cm:.3g} cm, L0 = {L0 * cm:.3g} cm, over the "
        f"free-arc regime 2 L0/pi = {l1 * cm:.3f} cm < l < L0 (run times: min over {repeats} "
        "repeats after a warm-up, one scalar evaluation):",
        "",
        "| l (cm) | BVP on disks | arc (cm³) | BVP (cm³) | table (cm³) | arc - BVP "
        "| table - BVP | t arc | t BVP | t table |",
        "|---:|:---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    worst = (0.0, 0.0)
    for l in cells:
        l = float(l)
        shape = solve_membrane(radius=R, membrane_length=L0, cell_length=l)
        v_arc, v_table, v_bvp = arc.inner_volume(l), model.inner_volume(l), shape.inner_volume
        difference = (v_arc - v_bvp) / v_bvp
        worst = max(worst, (difference, l))
        t_arc = _time_per_call(lambda l=l: arc.inner_volume(l), repeats, 200)
        t_table = _time_per_call(lambda l=l: model.inner_volume(l), repeats, 200)
        t_bvp = _time_per_call(
            lambda l=l: solve_membrane(radius=R, membrane_length=L0, cell_length=l), repeats, 1)
        lines.append(
            f"| {l * cm:.3f} | {'yes' if shape.in_contact else 'no'} | {v_arc * cm3:.6f} "
            f"| {v_bvp * cm3:.6f} | {v_table * cm3:.6f} "
            f"| {difference:+.3%} | {(v_table - v_bvp) / v_bvp:+.1e} | {_format_time(t_arc)} "
            f"| {_format_time(t_bvp)} | {_format_time(t_table)} |"
        )
    # The whole regime, densely, with the (validated) table.
    dense = np.linspace(l1, L0, 20001)[1:-1]
    inner = (arc.inner_volume(dense) - model.inner_volume(dense)) / model.inner_volume(dense)
    outer = (arc.outer_volume(dense) - model.outer_volume(dense)) / model.outer_volume(dense)
    i, j = int(np.argmax(np.abs(inner))), int(np.argmax(np.abs(outer)))
    batch = np.linspace(l1, L0, 1000)
    t_arc_batch = _time_per_call(lambda: arc.inner_volume(batch), repeats, 20) / batch.size
    t_table_batch = _time_per_call(lambda: model.inner_volume(batch), repeats, 20) / batch.size
    lines += [
        "",
        f"Table: {samples} BVP solutions, built once per geometry in "
        f"{table.build_seconds:.2f} s. Vectorised over 1000 lengths: arc "
        f"{_format_time(t_arc_batch)}, table {_format_time(t_table_batch)} per length.",
        f"Max arc - BVP difference of the inner volume at the lengths above: "
        f"{worst[0]:+.3%} (l = {worst[1] * cm:.3f} cm); over the whole free-arc regime "
        f"(table, 20000 lengths): {inner[i]:+.3%} of the inner volume at l = "
        f"{dense[i] * cm:.3f} cm, {outer[j]:+.3%} of the outer volume at l = "
        f"{dense[j] * cm:.3f} cm.",
        f"The BVP membrane touches the disks below l_c = {table.onset * cm:.3f} cm (arc: "
        f"{l1 * cm:.3f} cm); critical length (max outer volume) BVP {model.critical_length * cm:.3f}"
        f" cm, arc {arc.critical_length * cm:.3f} cm.",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m apam_gym.reports.membrane_report``: arc model against the membrane BVP, error and run time."""
    parser = argparse.ArgumentParser(
        prog="python -m apam_gym.reports.membrane_report",
        description="Compare the circular-arc APAM model with the membrane BVP (paper eq. 6) "
                    "and its tabulation: inner volume, error and run time; prints Markdown.")
    parser.add_argument("--radius", type=float, default=0.0254, help="disk radius R (m)")
    parser.add_argument("--membrane-length", type=float, default=0.0381,
                        help="membrane length L0 (m), < 2 R")
    parser.add_argument("--lengths", type=int, default=10,
                        help="number of cell lengths in the table (>= 1)")
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                        help=f"BVP solutions in the table of MembraneApam (>= {MIN_SAMPLES})")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (>= 1)")
    add_docs_option(parser, DOCS_PAGE)
    args = parser.parse_args(argv)
    if args.lengths < 1 or args.repeats < 1:
        parser.error("--lengths and --repeats must be >= 1")
    if args.docs is not None:
        check_block(args.docs, "membrane")
    try:
        text = report(radius=args.radius, membrane_length=args.membrane_length,
                      lengths=args.lengths, samples=args.samples, repeats=args.repeats)
    except ValueError as error:
        parser.error(str(error))
    print(text)
    if args.docs is not None:
        write_block(args.docs, "membrane", text, command_line(parser.prog, argv))


if __name__ == "__main__":
    main()
