"""Table III over several seeds: the per-seed rows of finished runs, pooled per configuration.

Each ``edgeparts experiment paper-sim`` run writes ``table3.csv``, one row per configuration
and object with the planner's and the transfer's counts. :func:`read_table3` reads one such
file (checking its columns and counts), :func:`pool_table3` pools the rows of several runs
per (configuration, object) and :func:`write_pooled` writes

- ``table3.csv``: every run's rows, one per (configuration, seed, object), the counts and
  the seed's ratio with its 95% Katz interval;
- ``table3_pooled.csv`` / ``table3_pooled.md``: per (configuration, object) the summed
  counts, the pooled ratio with its 95% Katz interval, and the range of the seeds' ratios.

The pooled interval treats the seeds' grasps as one binomial sample per planner and
transfer; it does not include the between-seed spread that comes from each seed choosing
its own part, which the per-seed range shows.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edgeparts.errors import FileFormatError, InputError
from edgeparts.io.files import write_text_atomic
from edgeparts.sim.stats import transfer_ratio

__all__ = ["COLUMNS", "POOLED_FILES", "pool_table3", "read_table3", "write_pooled"]

#: What :func:`write_pooled` writes into its output folder.
POOLED_FILES = ("table3.csv", "table3_pooled.csv", "table3_pooled.md")

#: Columns of a run's ``table3.csv`` that pooling needs (the run also writes the ratios).
COLUMNS = (
    "config",
    "seed",
    "object",
    "planner_successes",
    "planner_n",
    "transfer_successes",
    "transfer_n",
)
_COUNTS = COLUMNS[3:]


def read_table3(path: str | Path) -> list[dict[str, Any]]:
    """Read the per-object rows of one run's ``table3.csv``.

    Parameters
    ----------
    path : str or Path
        A run folder (its ``table3.csv`` is read) or the CSV file itself.

    Returns
    -------
    list of dict
        One dict per row with the keys of :data:`COLUMNS`: ``config`` and ``object`` str,
        ``seed`` and the four counts int, ``0 <= successes <= n``, ``n >= 1``.

    Raises
    ------
    InputError
        No such file.
    FileFormatError
        Missing columns, a count that is not a non-negative integer, more
        successes than grasps, or a repeated (config, object).
    """
    p = Path(path)
    if p.is_dir():
        p = p / "table3.csv"
    if not p.is_file():
        msg = f"No Table III at {p}: give a finished paper-sim folder or its table3.csv."
        raise InputError(msg)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        msg = f"{p} is not a UTF-8 CSV file; expected a paper-sim table3.csv."
        raise FileFormatError(msg) from None
    with io.StringIO(text, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            msg = f"{p} lacks the columns {', '.join(missing)}; expected {', '.join(COLUMNS)}."
            raise FileFormatError(msg)
        rows = []
        seen = set()
        for line, raw in enumerate(reader, start=2):
            row: dict[str, Any] = {"config": raw["config"], "object": raw["object"]}
            for key in ("seed", *_COUNTS):
                try:
                    row[key] = int(raw[key])
                except (TypeError, ValueError):
                    msg = f"{p} line {line}: {key} {raw[key]!r} is not an integer."
                    raise FileFormatError(msg) from None
            for who in ("planner", "transfer"):
                k, n = row[f"{who}_successes"], row[f"{who}_n"]
                if n < 1 or not 0 <= k <= n:
                    msg = (
                        f"{p} line {line}: {who} {k} of {n}; expected 0 <= successes <= n, n >= 1."
                    )
                    raise FileFormatError(msg)
            key2 = (row["config"], row["object"])
            if key2 in seen:
                msg = f"{p} line {line}: a second row for {key2[0]} on {key2[1]}."
                raise FileFormatError(msg)
            seen.add(key2)
            rows.append(row)
    if not rows:
        msg = f"{p} has no rows."
        raise FileFormatError(msg)
    return rows


def _ratio(counts: dict[str, Any]) -> tuple[float, float, float]:
    return transfer_ratio(
        counts["transfer_successes"],
        counts["transfer_n"],
        counts["planner_successes"],
        counts["planner_n"],
    )


def pool_table3(runs: Sequence[Sequence[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Pool the Table III rows of several runs per (configuration, object).

    Parameters
    ----------
    runs : sequence of row lists
        Each as returned by :func:`read_table3`, one per run (seed).

    Returns
    -------
    list of dict
        In order of first appearance: ``config``, ``object``, ``seeds`` (sorted ints), the
        summed counts, ``ratio``, ``low``, ``high`` (pooled, 95% Katz) and ``seed_ratios``
        (each seed's ratio, in the order of ``seeds``).

    Raises
    ------
    InputError
        No runs, or two runs giving the same seed for the same (configuration, object).
    """
    if not runs:
        msg = "Give at least one run to pool."
        raise InputError(msg)
    pooled: dict[tuple[str, str], dict[str, Any]] = {}
    for rows in runs:
        for row in rows:
            key = (row["config"], row["object"])
            entry = pooled.setdefault(
                key,
                {"config": key[0], "object": key[1], "per_seed": {}, **dict.fromkeys(_COUNTS, 0)},
            )
            if row["seed"] in entry["per_seed"]:
                msg = f"Seed {row['seed']} appears twice for {key[0]} on {key[1]}."
                raise InputError(msg)
            entry["per_seed"][row["seed"]] = _ratio(row)[0]
            for c in _COUNTS:
                entry[c] += row[c]
    out = []
    for entry in pooled.values():
        per_seed = entry.pop("per_seed")
        seeds = sorted(per_seed)
        ratio, low, high = _ratio(entry)
        out.append(
            {
                **entry,
                "seeds": seeds,
                "ratio": ratio,
                "low": low,
                "high": high,
                "seed_ratios": [per_seed[s] for s in seeds],
            }
        )
    return out


def write_pooled(
    runs: Sequence[Sequence[dict[str, Any]]], out: str | Path, *, target: float = 2.5
) -> list[dict[str, Any]]:
    """Write ``table3.csv`` (per seed), ``table3_pooled.csv`` and ``table3_pooled.md`` into out.

    Parameters
    ----------
    runs : sequence of row lists
        As for :func:`pool_table3`.
    out : str or Path
        Folder, created if missing.
    target : float
        The ratio the Markdown table compares each pooled ratio with (2.5).

    Returns
    -------
    list of dict
        The pooled rows (:func:`pool_table3`).
    """
    pooled = pool_table3(runs)
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        msg = f"Output {folder} is a file; give a folder."
        raise InputError(msg)
    folder.mkdir(parents=True, exist_ok=True)
    lines = [",".join((*COLUMNS, "ratio", "ratio_low", "ratio_high"))]
    for rows in runs:
        for r in rows:
            ratio, low, high = _ratio(r)
            lines.append(
                ",".join(str(r[c]) for c in COLUMNS) + f",{ratio:.6f},{low:.6f},{high:.6f}"
            )
    write_text_atomic(folder / "table3.csv", "\n".join(lines) + "\n")
    head = "config,object,seeds," + ",".join(_COUNTS) + ",ratio,ratio_low,ratio_high,seed_ratios"
    pcsv = [head]
    md = [
        "# Table III pooled over seeds (K = 1)",
        "",
        "Counts summed over the seeds; the ratio is transfer / planner with a 95% Katz "
        "interval on the pooled counts (it does not include the between-seed spread of the "
        "part each seed chose: see the seeds' range).",
        "",
        "| config | object | seeds | planner | transfer | ratio (95%) | seeds' ratios "
        f"| >= {target:g}x, low > 1.5x |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in pooled:
        seeds = " ".join(str(s) for s in p["seeds"])
        sr = " ".join(f"{x:.2f}" for x in p["seed_ratios"])
        pcsv.append(
            f"{p['config']},{p['object']},{seeds},"
            + ",".join(str(p[c]) for c in _COUNTS)
            + f",{p['ratio']:.6f},{p['low']:.6f},{p['high']:.6f},{sr}"
        )
        ok = "yes" if p["ratio"] >= target and p["low"] > 1.5 else "no"
        md.append(
            f"| {p['config']} | {p['object']} | {seeds} "
            f"| {100 * p['planner_successes'] / p['planner_n']:.1f}% "
            f"({p['planner_successes']} / {p['planner_n']}) "
            f"| {100 * p['transfer_successes'] / p['transfer_n']:.1f}% "
            f"({p['transfer_successes']} / {p['transfer_n']}) "
            f"| {p['ratio']:.2f}x ({p['low']:.2f}-{p['high']:.2f}) | {sr} | {ok} |"
        )
    write_text_atomic(folder / "table3_pooled.csv", "\n".join(pcsv) + "\n")
    write_text_atomic(folder / "table3_pooled.md", "\n".join(md) + "\n")
    return pooled
