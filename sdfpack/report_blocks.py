"""Result tables in hand-written markdown, filled from benchmark records.

The README and ``benchmarks/RESULTS.md`` mark each generated table with a pair of comments::

    <!-- bench NAME TABLE [METHODS] -->
    ...generated lines...
    <!-- /bench -->

NAME names a benchmark directory (given on the command line of ``benchmarks.publish``), TABLE
is an order setting (``fixed``, ``decreasing``, ``controllable``: the results table),
``ORDER-twin`` (the execution table of a twin mode), ``timing`` (SDF-Min's time per decision)
or ``rate`` (the measured rate and the core-hours of the paper's protocol); METHODS, a comma
list, keeps only those methods' records (include ``dblf`` for the change against DBLF).
Everything between the comments is replaced; the text around them is left as written.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from sdfpack.bench_records import CaseRecord
from sdfpack.report import protocol_rate, timing_table, twin_table, volume_table

BLOCK = re.compile(r"<!-- bench (?P<name>[\w.-]+) (?P<table>[\w-]+)(?: (?P<methods>[\w,]+))? -->"
                   r"\n(?P<body>.*?)<!-- /bench -->", re.S)


def block_lines(records: Sequence[CaseRecord], table: str) -> list[str]:
    """The generated lines of one TABLE (see the module docstring).

    Raises:
        ValueError: an unknown table, or one the records have nothing for.
    """
    if table == "timing":
        lines = timing_table(records)
    elif table == "rate":
        lines = [protocol_rate(records)] if records else []
    elif table.endswith("-twin"):
        lines = twin_table(records, table.removesuffix("-twin"))
    elif table in {r.order for r in records}:
        lines = volume_table(records, table)
    else:
        raise ValueError(f"table '{table}': expected an order setting of the records, "
                         "ORDER-twin, timing or rate")
    if not lines:
        raise ValueError(f"table '{table}': the records have nothing for it")
    return lines


def fill_blocks(text: str, sources: Mapping[str, Sequence[CaseRecord]]) -> tuple[str, int]:
    """``text`` with every block whose NAME is in ``sources`` regenerated from its records.

    Returns:
        The new text and the number of blocks filled (blocks of other names are kept).

    Raises:
        ValueError: a block's table cannot be made from its records.
    """
    filled = 0

    def fill(match: re.Match) -> str:
        nonlocal filled
        name, table, methods = match["name"], match["table"], match["methods"]
        if name not in sources:
            return match[0]
        records = sources[name]
        if methods:
            keep = set(methods.split(","))
            records = [r for r in records if r.method in keep]
        head = f"{name} {table}" + (f" {methods}" if methods else "")
        try:
            lines = block_lines(records, table)
        except ValueError as exc:
            raise ValueError(f"block '{head}': {exc}") from None
        filled += 1
        return f"<!-- bench {head} -->\n" + "\n".join(lines) + "\n<!-- /bench -->"

    return BLOCK.sub(fill, text), filled
