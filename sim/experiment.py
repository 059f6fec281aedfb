"""The paper's simulated experiment (Sec. V-A, Tables I-III): leave-one-out grasp transfer.

For each of the four objects: build a training model from surface-normal grasps (Table II
is their success rate), learn a part dictionary from the three other objects (100 parts by
default), transfer grasps to the held-out object from its visual model alone (Eq. 12) with
the best part (K = 1, Table I) and with the K best, execute grasps sampled from the
transferred density, and compare the rates (Table III).

Everything lands in one output folder, with checkpoints, so an interrupted run resumes (the
folder's layout is :class:`edgeparts.sim.run_layout.RunLayout`):

- ``models/NAME.npz`` training models, ``dictionaries/NAME.npz`` parts learned without NAME;
- ``table1.md/.csv`` (K = 1), ``table1_k{K}.md/.csv``, ``table2.md/.csv``,
  ``table3.md/.csv``, ``table3.png/.svg`` (with a reference column: grasps drawn from each
  object's own g_o, what a perfect transfer could reach);
- ``parts.md/.csv``: the parts each fold chose and how the grasps of each fared;
- ``experiment.json``: every parameter, seed, chosen part and count;
- ``checkpoints/``: finished batches of grasps and parts.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgeparts import geometry, io
from edgeparts.errors import InputError
from edgeparts.io.files import write_text_atomic
from edgeparts.models import ObjectLibrary, ObjectModel, PartDictionary
from edgeparts.parallel import run_tasks, task_seeds
from edgeparts.parts import PoseSource, TransferSettings, rank_parts, transfer
from edgeparts.pose import AlignmentOptions
from edgeparts.sim.objects import OBJECTS, Mesh
from edgeparts.sim.run_layout import RunLayout
from edgeparts.sim.simulate import (
    GraspBatch,
    SimSettings,
    build_model,
    execute_poses,
    load_batches,
    planner_points,
    simulate_grasps,
)
from edgeparts.sim.stats import RateRow, transfer_ratio, write_table

__all__ = [
    "CANDIDATES",
    "CONFIGS",
    "DEFAULT",
    "PAPER",
    "PAPER_TABLES",
    "SELECTED",
    "ExperimentConfig",
    "TransferConfig",
    "dynamic_check",
    "experiment_meshes",
    "load_run",
    "run_paper_sim",
    "training_model",
]

# The paper's Tables I and II: (successes, total) per object.
PAPER_TABLES = {
    "transfer": {
        "goblet": (4948, 23645),
        "mug": (5756, 15191),
        "teapot": (4715, 17712),
        "wine_glass": (3265, 18267),
    },
    "planner": {
        "goblet": (9236, 157282),
        "mug": (15119, 119913),
        "teapot": (11453, 136415),
        "wine_glass": (8096, 126254),
    },
}


@dataclass(frozen=True)
class TransferConfig:
    """One way of ranking parts and executing transferred grasps, run on the same models.

    Attributes
    ----------
    name : str
        Names its tables, dictionaries and checkpoints (letters, digits, ``-``, ``_``).
    settings : TransferSettings
        Ranking and transfer (:class:`edgeparts.parts.TransferSettings`).
    sample_bandwidth : (metres, radians), optional
        Kernel with which the executed grasps are drawn from h_delta (see
        :func:`edgeparts.parts.transfer`); None: h_delta's own kernels.
    per_fold : tuple of (str, TransferConfig), optional
        Per held-out object, the configuration its fold uses instead (a nested
        leave-one-out choice, :mod:`edgeparts.sim.selection`); a fold not listed uses
        ``settings`` and ``sample_bandwidth``. See :meth:`for_fold`.
    """

    name: str
    settings: TransferSettings = field(default_factory=TransferSettings)
    sample_bandwidth: tuple[float, float] | None = (0.002, 0.03)
    per_fold: tuple[tuple[str, TransferConfig], ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name) or not all(
            ch.isalnum() or ch in "-_" for ch in self.name
        ):
            msg = f"Expected a configuration name of letters, digits, - and _, got {self.name!r}."
            raise InputError(msg)
        if not isinstance(self.settings, TransferSettings):
            msg = f"Expected TransferSettings, got {type(self.settings).__name__}."
            raise InputError(msg)
        if self.sample_bandwidth is not None:
            h, sigma = (float(v) for v in self.sample_bandwidth)
            if not (h > 0 and 0 < sigma <= math.pi):
                msg = f"Expected a sample bandwidth (m > 0, rad), got {self.sample_bandwidth!r}."
                raise InputError(msg)
            object.__setattr__(self, "sample_bandwidth", (h, sigma))
        folds = tuple(self.per_fold)
        if not all(
            isinstance(f, tuple) and len(f) == 2 and isinstance(f[1], TransferConfig) for f in folds
        ) or len({f[0] for f in folds}) != len(folds):
            msg = f"Expected per_fold as distinct (held-out object, TransferConfig), got {folds!r}."
            raise InputError(msg)
        object.__setattr__(self, "per_fold", folds)

    def for_fold(self, held_out: str) -> TransferConfig:
        """The configuration of the fold that holds ``held_out`` out (named as this one)."""
        for name, tc in self.per_fold:
            if name == held_out:
                return TransferConfig(self.name, tc.settings, tc.sample_bandwidth)
        return TransferConfig(self.name, self.settings, self.sample_bandwidth)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        out: dict[str, Any] = {
            "name": self.name,
            "settings": self.settings.as_dict(),
            "sample_bandwidth": None
            if self.sample_bandwidth is None
            else list(self.sample_bandwidth),
        }
        if self.per_fold:
            out["per_fold"] = {name: tc.as_dict() for name, tc in self.per_fold}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransferConfig:
        """A configuration from :meth:`as_dict` output."""
        bandwidth = data.get("sample_bandwidth")
        return cls(
            name=str(data["name"]),
            settings=TransferSettings.from_dict(dict(data.get("settings", {}))),
            sample_bandwidth=None if bandwidth is None else tuple(bandwidth),
            per_fold=tuple(
                (str(name), cls.from_dict(tc)) for name, tc in data.get("per_fold", {}).items()
            ),
        )


#: The paper's method as it stood before issue 14: c = 5, alignments sampled from q^c around
#: six modes, f with the models' own grasp kernel (5 mm, 0.3 rad), Eq. 12's absolute weights;
#: executed grasps drawn from h_delta with a (2 mm, 0.03 rad) kernel (the paper does not say
#: with which kernel it sampled; its own, 5 mm / 0.3 rad, spoils most force-closure grasps).
PAPER = TransferConfig("paper")


def _alignment(max_tilt_deg: float | None) -> AlignmentOptions:
    if max_tilt_deg is None:
        return AlignmentOptions()
    return AlignmentOptions(n_modes=24, n_refine=32, max_tilt=math.radians(max_tilt_deg))


def _candidate(
    name: str,
    poses: str,
    c: float,
    rank_bandwidth: tuple[float, float] | None,
    sample: tuple[float, float],
    max_tilt_deg: float | None,
) -> TransferConfig:
    return TransferConfig(
        name,
        TransferSettings(
            c=c,
            poses=PoseSource.parse(poses),
            bandwidth=rank_bandwidth,
            alignment=_alignment(max_tilt_deg),
        ),
        sample,
    )


_FINE, _MID = (0.002, 0.03), (0.003, 0.1)  # ranking kernels (metres, radians)
_SHARP, _PAPER_SAMPLE = (0.001, 0.015), (0.002, 0.03)  # execution kernels

#: The candidates of the nested leave-one-out selection (:mod:`edgeparts.sim.selection`),
#: fixed before the selection executed any of them: the paper's method, then the remedies
#: of issue 14 one by one and together: alignments at the modes of q (the paper's
#: c -> infinity limit, per mode) or from q^c at c = 50; 24 modes with an upright prior
#: that keeps the part's z axis within 30 deg ("upright") or 10 deg ("level") of the
#: object's, tilted modes kept only on evidence; a ranking kernel that sees 1-2 mm and
#: 1-2 deg (2 mm, 0.03 rad: "fine") or 3 mm, 0.1 rad ("mid"); a narrower execution kernel
#: (1 mm, 0.015 rad: "sharp"). The "level" candidates were added after the decomposition
#: of the paper's configuration on seed 0 (docs/simulation.md).
CANDIDATES: dict[str, TransferConfig] = {
    c.name: c
    for c in (
        PAPER,
        _candidate("modes", "modes", 5.0, None, _PAPER_SAMPLE, None),
        _candidate("modes-upright", "modes", 5.0, None, _PAPER_SAMPLE, 30.0),
        _candidate("modes-upright-sharp", "modes", 5.0, None, _SHARP, 30.0),
        _candidate("modes-upright-fine-sharp", "modes", 5.0, _FINE, _SHARP, 30.0),
        _candidate("modes-level-sharp", "modes", 5.0, None, _SHARP, 10.0),
        _candidate("modes-level-fine-sharp", "modes", 5.0, _FINE, _SHARP, 10.0),
        _candidate("modes-level-mid-sharp", "modes", 5.0, _MID, _SHARP, 10.0),
        _candidate("c50-level-fine-sharp", "sampled", 50.0, _FINE, _SHARP, 10.0),
    )
}

#: The fold of each held-out object and the candidate the nested leave-one-out selection
#: chose for it from the three training objects alone (:mod:`edgeparts.sim.selection`;
#: ``edgeparts experiment select -o OUT --workers 2 --seed 0 --inner-parts 25
#: --inner-grasps 300`` on the default scale's seed-0 training models, 2026-12-20; the
#: scores are in docs/results/selection.md and selection.json).
SELECTED: dict[str, str] = {
    "goblet": "modes-level-sharp",
    "mug": "modes-level-mid-sharp",
    "teapot": "c50-level-fine-sharp",
    "wine_glass": "modes",
}

#: The default configuration: per fold the selected candidate; for objects outside the
#: four (folds the selection has not seen), modes-level-sharp (each fold chose a different
#: candidate; this one is the goblet fold's, and it is the plainest of the "level" ones).
DEFAULT = TransferConfig(
    "default",
    CANDIDATES["modes-level-sharp"].settings,
    CANDIDATES["modes-level-sharp"].sample_bandwidth,
    per_fold=tuple((fold, CANDIDATES[name]) for fold, name in SELECTED.items()),
)

#: Named configurations for the command line.
CONFIGS: dict[str, TransferConfig] = {"default": DEFAULT, **CANDIDATES}


@dataclass(frozen=True)
class ExperimentConfig:
    """Parameters of :func:`run_paper_sim` (defaults: the issue's default scale).

    Attributes
    ----------
    objects : tuple of str
        Object names (:data:`edgeparts.sim.objects.OBJECTS`); at least three.
    n_grasps : int
        Surface-normal grasps per training object (the paper: 100 000-150 000).
    n_parts : int
        Candidate parts per fold (the paper: 100).
    n_eval : int
        Grasps sampled from each transferred density and executed (paper: 15 000-24 000).
    n_reference : int or None
        Grasps drawn from each object's own g_o and executed for Table III's reference
        column (what a perfect transfer could reach; not part of the paper's protocol).
        Default ``min(n_eval, 1000)``: 1000 give a 95% interval of about +-3%.
    ks : tuple of int
        Dictionary sizes K to evaluate; 1 is Table I.
    configs : tuple of TransferConfig
        Ways of ranking and transferring, each evaluated on the same training models; the
        first is the main one (the reference column's kernel, the recording).
    n_points : int
        Surface points of each visual model v_o.
    bc_samples : int
        Monte Carlo samples per Bhattacharyya coefficient.
    visual_bandwidth : (metres, radians)
        Kernel of the surface densities v_o.
    grasp_bandwidth : (metres, radians)
        Kernel of the grasp densities g_o stored in the models.
    segments : int
        Angular resolution of the generated meshes (32: 3-5k triangles).
    seed : int
    sim : SimSettings
    """

    objects: tuple[str, ...] = ("goblet", "mug", "teapot", "wine_glass")
    n_grasps: int = 20_000
    n_parts: int = 100
    n_eval: int = 5_000
    n_reference: int | None = None
    ks: tuple[int, ...] = (1, 3)
    configs: tuple[TransferConfig, ...] = (DEFAULT, PAPER)
    n_points: int = 2000
    bc_samples: int = 4000
    visual_bandwidth: tuple[float, float] = (0.004, 0.3)
    grasp_bandwidth: tuple[float, float] = (0.005, 0.3)
    segments: int = 32
    seed: int = 0
    sim: SimSettings = field(default_factory=SimSettings)

    def __post_init__(self) -> None:
        unknown = [o for o in self.objects if o not in OBJECTS]
        if unknown or len(set(self.objects)) < 3 or len(set(self.objects)) != len(self.objects):
            msg = (
                f"Expected at least three distinct objects among {', '.join(OBJECTS)}, "
                f"got {', '.join(self.objects) or 'none'}."
            )
            raise InputError(msg)
        for name in ("n_grasps", "n_parts", "n_eval", "n_points", "bc_samples", "segments"):
            geometry.check_count(getattr(self, name), name)
        if self.n_reference is None:
            object.__setattr__(self, "n_reference", min(self.n_eval, 1000))
        geometry.check_count(self.n_reference, "n_reference")
        if not self.ks or any(
            isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in self.ks
        ):
            msg = f"Expected dictionary sizes K as ints >= 1, got {self.ks!r}."
            raise InputError(msg)
        configs = tuple(self.configs)
        names = [c.name for c in configs if isinstance(c, TransferConfig)]
        if not configs or len(names) != len(configs) or len(set(names)) != len(names):
            msg = f"Expected one or more TransferConfig with distinct names, got {configs!r}."
            raise InputError(msg)
        object.__setattr__(self, "configs", configs)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            msg = f"Expected the seed to be an int >= 0, got {self.seed!r}."
            raise InputError(msg)

    @property
    def main(self) -> TransferConfig:
        """The first configuration."""
        return self.configs[0]

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        return {
            "objects": list(self.objects),
            "n_grasps": self.n_grasps,
            "n_parts": self.n_parts,
            "n_eval": self.n_eval,
            "n_reference": self.n_reference,
            "ks": list(self.ks),
            "configs": [c.as_dict() for c in self.configs],
            "n_points": self.n_points,
            "bc_samples": self.bc_samples,
            "visual_bandwidth": list(self.visual_bandwidth),
            "grasp_bandwidth": list(self.grasp_bandwidth),
            "segments": self.segments,
            "seed": self.seed,
            "sim": self.sim.as_dict(),
        }


def load_run(output: str | Path) -> tuple[ExperimentConfig, dict[str, Any]]:
    """The configuration and ``experiment.json`` of a finished :func:`run_paper_sim` run.

    Raises
    ------
    InputError
        If the folder holds no finished run of this version.
    """
    path = RunLayout(output).experiment_json
    if not path.is_file():
        msg = f"{output}: no experiment.json; give the folder of a finished paper-sim run."
        raise InputError(msg)
    stored = json.loads(path.read_text(encoding="utf-8"))
    if stored.get("schema") != "edgeparts.experiment.paper-sim" or stored.get("version") != 2:
        msg = (
            f"{path}: not a version-2 paper-sim result (schema {stored.get('schema')!r}, "
            f"version {stored.get('version')!r}); rerun the experiment with this edgeparts."
        )
        raise InputError(msg)
    cfg = dict(stored["config"])
    config = ExperimentConfig(
        objects=tuple(cfg["objects"]),
        n_grasps=int(cfg["n_grasps"]),
        n_parts=int(cfg["n_parts"]),
        n_eval=int(cfg["n_eval"]),
        n_reference=int(cfg["n_reference"]),
        ks=tuple(int(k) for k in cfg["ks"]),
        configs=tuple(TransferConfig.from_dict(c) for c in cfg["configs"]),
        n_points=int(cfg["n_points"]),
        bc_samples=int(cfg["bc_samples"]),
        visual_bandwidth=tuple(cfg["visual_bandwidth"]),
        grasp_bandwidth=tuple(cfg["grasp_bandwidth"]),
        segments=int(cfg["segments"]),
        seed=int(cfg["seed"]),
        sim=SimSettings(**cfg["sim"]),
    )
    return config, stored


def _seed(config: ExperimentConfig, stage: int, index: int) -> int:
    """A seed for one stage of one object, derived from the run's seed."""
    ss = np.random.SeedSequence([config.seed, stage, index])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _say(log: Any, text: str) -> None:
    if log is not None:
        log(text)


def training_model(
    config: ExperimentConfig,
    mesh: Mesh,
    index: int,
    out: Path,
    *,
    workers: int = 1,
    scheduler: Any = None,
    log: Any = None,
    restart: bool = False,
) -> tuple[ObjectModel, GraspBatch]:
    """The training model of ``mesh`` (object ``index`` of ``config.objects``) and the
    surface-normal grasps it was built from, simulated into ``out/checkpoints`` (resumed
    from there unless ``restart``; refused if the mesh or the settings changed, see
    :func:`~edgeparts.sim.simulate.simulate_grasps`) and saved as ``out/models/NAME.npz``."""
    rng = np.random.default_rng(_seed(config, 0, index))
    points, normals = planner_points(mesh, rng)
    grasps = simulate_grasps(
        mesh,
        points,
        normals,
        config.n_grasps,
        seed=_seed(config, 1, index),
        settings=config.sim,
        workers=workers,
        scheduler=scheduler,
        checkpoint=RunLayout(out).grasps_checkpoint(mesh.name),
        progress=f"grasps on {mesh.name}",
        restart=restart,
    )
    model = build_model(
        mesh,
        points,
        normals,
        grasps,
        rng,
        n_points=config.n_points,
        visual_bandwidth=config.visual_bandwidth,
        grasp_bandwidth=config.grasp_bandwidth,
        metadata={"settings": config.sim.as_dict(), "seed": config.seed},
    )
    layout = RunLayout(out)
    layout.models.mkdir(parents=True, exist_ok=True)
    io.save_model(layout.model(mesh.name), model)
    ok = int(grasps.success.sum())
    _say(log, f"{mesh.name}: {ok} of {len(grasps)} surface-normal grasps succeeded")
    return model, grasps


def _sample_poses(
    dictionary: PartDictionary,
    model: ObjectModel,
    n: int,
    seed: int,
    tc: TransferConfig,
):
    got = transfer(
        dictionary,
        model.visual,
        n_grasps=n,
        rng=np.random.default_rng(seed),
        settings=tc.settings,
        sample_bandwidth=tc.sample_bandwidth,
    )
    return geometry.transform_from_pq(got.positions, got.quaternions), got


def _own_poses(
    model: ObjectModel, n: int, seed: int, bandwidth: tuple[float, float] | None
) -> np.ndarray:
    """``n`` palm poses drawn from the model's own g_o kernels with ``bandwidth``."""
    g = model.grasps
    if g is None:  # pragma: no cover - training models always have grasps
        msg = f"Model {model.name!r} has no grasps."
        raise InputError(msg)
    if bandwidth is not None:
        g = type(g)(*bandwidth).fit(g.positions_, g.quaternions_, g.weights_)
    return geometry.transform_from_pq(*g.sample(n, rng=np.random.default_rng(seed)))


def experiment_meshes(config: ExperimentConfig) -> dict[str, Mesh]:
    """The experiment's objects, by name, at its mesh resolution."""
    return {name: OBJECTS[name](segments=config.segments) for name in config.objects}


def _row(label: str, batch: GraspBatch) -> RateRow:
    return RateRow.from_counts(label, int(batch.success.sum()), len(batch))


def _write_parts_table(out: Path, tc: TransferConfig, folds: list[dict[str, Any]]) -> None:
    """``parts_NAME.md`` / ``.csv``: per fold, the chosen parts (rank, source object, radius,
    generality) and, for the largest K evaluated, how many of the executed grasps each part
    supplied and how many succeeded: which parts were chosen and how their grasps fared."""
    k_max = max(int(key[1:]) for key in folds[0] if key.startswith("k") and key[1:].isdigit())
    lines = [
        f"# Parts chosen per fold ({tc.name}), and the grasps each supplied (K = {k_max})",
        "",
        "| held out | rank | source | radius | generality | grasps | successes | rate |",
        "|---|---|---|---|---|---|---|---|",
    ]
    csv = ["held_out,rank,source,radius_m,generality,stderr,grasps,successes"]
    for fold in folds:
        run = fold[f"k{k_max}"]
        for rank, part in enumerate(fold["parts"][:k_max]):
            n, s = run["grasps_by_part"][rank], run["successes_by_part"][rank]
            rate = f"{100 * s / n:.1f}%" if n else "-"
            lines.append(
                f"| {fold['held_out']} | {rank + 1} | {part['source']} "
                f"| {1000 * part['radius_m']:.0f} mm "
                f"| {part['generality']:.3f} +- {part['stderr']:.3f} | {n} | {s} | {rate} |"
            )
            csv.append(
                f"{fold['held_out']},{rank + 1},{part['source']},{part['radius_m']:.6f},"
                f"{part['generality']:.6f},{part['stderr']:.6f},{n},{s}"
            )
    write_text_atomic(out / f"parts_{tc.name}.md", "\n".join(lines) + "\n")
    write_text_atomic(out / f"parts_{tc.name}.csv", "\n".join(csv) + "\n")


def _write_table3(
    out: Path,
    config: ExperimentConfig,
    planner: dict[str, RateRow],
    transferred: dict[str, dict[str, RateRow]],
    own: dict[str, RateRow],
) -> list[dict[str, Any]]:
    """``table3.md`` (wide: per object the planner, each configuration's K = 1 transfer and
    ratio with its 95% interval, the own-g_o reference and the paper's), ``table3.csv`` (long:
    one row per configuration and object, the counts) and the bar chart."""
    names = [tc.name for tc in config.configs]
    head = " | ".join(f"{n} transfer | {n} ratio (95%)" for n in names)
    lines = [
        "# Table III: success rates, surface-normal planner vs grasp transfer (K = 1)",
        "",
        "Ratios are transfer / planner with a 95% Katz interval. The own-g_o column draws grasps "
        f"from the object's own grasp density with the {config.main.name} configuration's "
        "kernel: what a perfect transfer could reach.",
        "",
        f"| object | planner | {head} | own g_o | paper planner | paper transfer | paper ratio |",
        "|---|---|" + "---|---|" * len(names) + "---|---|---|---|",
    ]
    csv = [
        "config,seed,object,planner_successes,planner_n,transfer_successes,transfer_n,"
        "ratio,ratio_low,ratio_high"
    ]
    rows = []
    for name, prow in planner.items():
        cells = []
        entry: dict[str, Any] = {"object": name, "planner": prow.rate, "own": own[name].rate}
        for tc in config.configs:
            trow = transferred[tc.name][name]
            ratio, low, high = transfer_ratio(
                trow.successes, trow.total, prow.successes, prow.total
            )
            cells.append(f"{100 * trow.rate:.1f}% | {ratio:.2f}x ({low:.2f}-{high:.2f})")
            csv.append(
                f"{tc.name},{config.seed},{name},{prow.successes},{prow.total},"
                f"{trow.successes},{trow.total},{ratio:.6f},{low:.6f},{high:.6f}"
            )
            entry[tc.name] = {"transfer": trow.rate, "ratio": ratio, "low": low, "high": high}
        pp = PAPER_TABLES["planner"].get(name)
        pt = PAPER_TABLES["transfer"].get(name)
        pr = pp[0] / pp[1] if pp else math.nan
        tr = pt[0] / pt[1] if pt else math.nan
        lines.append(
            f"| {name} | {100 * prow.rate:.1f}% | {' | '.join(cells)} "
            f"| {100 * own[name].rate:.1f}% "
            f"| {100 * pr:.1f}% | {100 * tr:.1f}% | {tr / pr:.2f}x |"
        )
        rows.append(entry)
    write_text_atomic(out / "table3.md", "\n".join(lines) + "\n")
    write_text_atomic(out / "table3.csv", "\n".join(csv) + "\n")
    from edgeparts.viz import plot_table3

    bars = []
    for name in planner:
        bar: dict[str, Any] = {
            "object": name,
            "planner": (planner[name].successes, planner[name].total),
        }
        for tc in config.configs:
            row = transferred[tc.name][name]
            bar[f"transfer ({tc.name})"] = (row.successes, row.total)
        bar["own g_o"] = (own[name].successes, own[name].total)
        bars.append(bar)
    plot_table3(bars, [out / "table3.png", out / "table3.svg"])
    return rows


def _fold(
    config: ExperimentConfig,
    tc: TransferConfig,
    i: int,
    name: str,
    models: dict[str, ObjectModel],
    mesh: Mesh,
    out: Path,
    workers: int,
    scheduler: Any,
    log: Any,
    restart: bool,
) -> tuple[dict[str, Any], dict[int, RateRow]]:
    """Rank parts without ``name``, transfer to it with every K and execute the grasps."""
    tc = tc.for_fold(name)
    layout = RunLayout(out)
    library = ObjectLibrary([models[o] for o in config.objects if o != name])
    dictionary, report = rank_parts(
        library,
        n_parts=config.n_parts,
        keep=max(config.ks),
        settings=tc.settings,
        seed=_seed(config, 2, i),
        n_samples=config.bc_samples,
        workers=workers,
        scheduler=scheduler,
        checkpoint=layout.parts_checkpoint(tc.name, name),
        progress=f"parts for {name} ({tc.name})",
        restart=restart,
    )
    layout.dictionary(tc.name, name).parent.mkdir(parents=True, exist_ok=True)
    io.save_dictionary(layout.dictionary(tc.name, name), dictionary)
    fold: dict[str, Any] = {
        "held_out": name,
        "config": tc.as_dict(),
        "parts": [],
        "rejected": {r.value: n for r, n in report.rejections.items()},
    }
    for rp in dictionary.parts:
        fold["parts"].append(
            {
                "source": rp.part.source,
                "radius_m": rp.part.radius,
                "centre_m": [float(x) for x in rp.part.centre],
                "n_points": rp.part.n_points,
                "n_grasps": rp.part.n_grasps,
                "generality": rp.generality,
                "stderr": rp.stderr,
            }
        )
    rows = {}
    for k in config.ks:
        top_k = PartDictionary(dictionary.parts[:k], c=dictionary.c, params=dictionary.params)
        poses, got = _sample_poses(top_k, models[name], config.n_eval, _seed(config, 3 + k, i), tc)
        batch = execute_poses(
            mesh,
            poses,
            settings=config.sim,
            workers=workers,
            scheduler=scheduler,
            checkpoint=layout.transfer_checkpoint(tc.name, k, name),
            progress=f"transferred grasps on {name} (K={k}, {tc.name})",
            restart=restart,
        )
        rows[k] = _row(name, batch)
        fold[f"k{k}"] = {
            "successes": int(batch.success.sum()),
            "total": len(batch),
            "part_weights": [float(w) for w in got.part_weights],
            "successes_by_part": [int((batch.success & (got.part == j)).sum()) for j in range(k)],
            "grasps_by_part": [int((got.part == j).sum()) for j in range(k)],
            # Per part, the modes of q_p on the held-out object (part -> object frame).
            "alignments": [np.round(m, 9).tolist() for m in got.alignments],
        }
        _say(
            log,
            f"{name}, K={k} ({tc.name}): {fold[f'k{k}']['successes']} of {len(batch)} succeeded",
        )
    return fold, rows


def run_paper_sim(
    config: ExperimentConfig,
    output: str | Path,
    *,
    workers: int = 1,
    scheduler: Any = None,
    log: Any = print,
    restart: bool = False,
) -> dict[str, Any]:
    """Run the leave-one-out experiment of Sec. V-A and write its tables (module docstring).

    Parameters
    ----------
    config : ExperimentConfig
    output : path
        Output folder (created); rerunning with the same config resumes from its checkpoints.
        Each checkpoint's key holds the content digests of its inputs (the meshes, the
        planner's points, the training models, the executed poses) and every setting, so
        a rerun after the meshes or settings changed is refused, naming what changed.
    workers, scheduler
        See :func:`edgeparts.parallel.run_tasks`; results do not depend on them.
    log : callable, optional
        Called with one line of text per step (default ``print``); ``None`` for silence.
    restart : bool
        Discard the results in every checkpoint the run uses and compute them again.

    Returns
    -------
    dict
        The contents of ``experiment.json``.
    """
    out = Path(output)
    layout = RunLayout(out)
    for folder in (layout.models, layout.dictionaries, layout.checkpoints):
        folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    meshes = experiment_meshes(config)
    models: dict[str, ObjectModel] = {}
    planner_rows: dict[str, RateRow] = {}
    for i, name in enumerate(config.objects):
        models[name], grasps = training_model(
            config,
            meshes[name],
            i,
            out,
            workers=workers,
            scheduler=scheduler,
            log=log,
            restart=restart,
        )
        planner_rows[name] = _row(name, grasps)
    write_table(
        list(planner_rows.values()),
        out / "table2.md",
        out / "table2.csv",
        "Table II: surface-normal planner",
    )
    transfer_rows: dict[str, dict[int, dict[str, RateRow]]] = {}
    folds: dict[str, list[dict[str, Any]]] = {}
    for tc in config.configs:
        transfer_rows[tc.name] = {k: {} for k in config.ks}
        folds[tc.name] = []
        for i, name in enumerate(config.objects):
            fold, rows = _fold(
                config, tc, i, name, models, meshes[name], out, workers, scheduler, log, restart
            )
            folds[tc.name].append(fold)
            for k, row in rows.items():
                transfer_rows[tc.name][k][name] = row
        for k in config.ks:
            stem = f"table1_{tc.name}" + ("" if k == 1 else f"_k{k}")
            write_table(
                list(transfer_rows[tc.name][k].values()),
                out / f"{stem}.md",
                out / f"{stem}.csv",
                f"Table I ({tc.name}): grasps transferred to a new object (K = {k})",
            )
        _write_parts_table(out, tc, folds[tc.name])
    k_main = 1 if 1 in config.ks else min(config.ks)
    own_rows = {}
    for i, name in enumerate(config.objects):
        # the kernel the main configuration drew this object's transferred grasps with
        poses = _own_poses(
            models[name],
            int(config.n_reference or 1),
            _seed(config, 3, i),
            config.main.for_fold(name).sample_bandwidth,
        )
        batch = execute_poses(
            meshes[name],
            poses,
            settings=config.sim,
            workers=workers,
            scheduler=scheduler,
            checkpoint=layout.own_checkpoint(config.main.name, name),
            progress=f"grasps from {name}'s own g_o",
            restart=restart,
        )
        own_rows[name] = _row(name, batch)
    table3 = _write_table3(
        out,
        config,
        planner_rows,
        {tc.name: transfer_rows[tc.name][k_main] for tc in config.configs},
        own_rows,
    )
    result = {
        "schema": "edgeparts.experiment.paper-sim",
        "version": 2,
        "config": config.as_dict(),
        "seeds": {
            name: {
                "planner_points": _seed(config, 0, i),
                "grasps": _seed(config, 1, i),
                "parts": _seed(config, 2, i),
                "own_g_o": _seed(config, 3, i),
                **{f"transfer_k{k}": _seed(config, 3 + k, i) for k in config.ks},
            }
            for i, name in enumerate(config.objects)
        },
        "quality": {
            "measure": "Ferrari-Canny epsilon, L1 wrench space",
            "mu": config.sim.mu,
            "palm_mu": config.sim.palm_mu,
            "cone_edges": config.sim.n_edges,
            "torque_scale_m": {n: meshes[n].max_radius(meshes[n].centre_of_mass()) for n in meshes},
            "threshold": config.sim.threshold,
        },
        "table2": {n: r.as_dict() for n, r in planner_rows.items()},
        "table1": {
            tc.name: {
                str(k): {n: r.as_dict() for n, r in rows.items()}
                for k, rows in transfer_rows[tc.name].items()
            }
            for tc in config.configs
        },
        "table3": table3,
        "own": {n: r.as_dict() for n, r in own_rows.items()},
        "folds": folds,
        "paper": {k: {n: list(v) for n, v in t.items()} for k, t in PAPER_TABLES.items()},
        "wall_time_s": time.perf_counter() - started,
    }
    write_text_atomic(layout.experiment_json, json.dumps(result, indent=2) + "\n")
    return result


# -- the dynamic oracle -----------------------------------------------------------------------


def _dynamic_task(shared: tuple, task: tuple, seed: np.random.SeedSequence) -> np.ndarray:
    """(n, 2) of (epsilon, held) for each pose of ``task = (object name, poses)``."""
    from edgeparts.sim.dynamics import lift_test
    from edgeparts.sim.grasping import GraspStatus, execute_grasp
    from edgeparts.sim.quality import ferrari_canny
    from edgeparts.sim.simulate import _world

    meshes, settings = shared
    name, poses = task
    mesh = meshes[name]
    client, hand, body, centre, scale = _world(mesh)
    rng = np.random.default_rng(seed)
    out = np.zeros((len(poses), 2))
    for i, pose in enumerate(poses):
        res = execute_grasp(
            client, hand, body, pose, spread=settings.spread, backoff=settings.backoff
        )
        if res.status is not GraspStatus.OK or res.n_contacts == 0:
            continue
        q = ferrari_canny(
            res.positions,
            res.normals,
            centre,
            scale,
            settings.quality(),
            friction=settings.friction(res.fingers),
        )
        dyn = lift_test(mesh, res, mu=settings.mu, rng=rng, closing=0.1)
        out[i] = (q.epsilon, float(dyn.held))
    return out


def dynamic_check(
    config: ExperimentConfig,
    output: str | Path,
    *,
    n: int = 200,
    workers: int = 1,
    scheduler: Any = None,
) -> dict[str, Any]:
    """The stricter oracle on a finished run: held rates of planner and transferred grasps.

    For each object, the first ``n`` executed surface-normal grasps and the first ``n``
    executed K = 1 transferred grasps of the run in ``output`` are executed again and
    replayed with dynamics (:func:`edgeparts.sim.dynamics.lift_test`: squeeze with finite
    force, fingers closing at most 0.1 rad beyond contact, lift 12 cm, shake). Writes
    ``table_dynamic.md`` and ``.csv`` (held rates, and how often epsilon and the dynamic
    test agree) and returns them.
    """
    from edgeparts.sim.grasping import GraspStatus

    out = Path(output)
    layout = RunLayout(out)
    meshes = experiment_meshes(config)
    tasks = []
    for name in config.objects:
        for kind, folder in (
            ("planner", layout.grasps_checkpoint(name)),
            ("transfer", layout.transfer_checkpoint(config.main.name, 1, name)),
        ):
            batch = load_batches(folder, config.sim.threshold)
            ok = batch.status == list(GraspStatus).index(GraspStatus.OK)
            executed = batch.requested[ok][:n]
            for start in range(0, len(executed), 25):
                tasks.append((name, kind, executed[start : start + 25]))
    results = run_tasks(
        _dynamic_task,
        [(name, poses) for name, _, poses in tasks],
        shared=(meshes, config.sim),
        seeds=task_seeds(config.seed, len(tasks)),
        workers=workers,
        scheduler=scheduler,
        progress="dynamic replays",
    )
    table: dict[str, dict[str, Any]] = {}
    for i, (name, kind, _) in enumerate(tasks):
        entry = table.setdefault(name, {}).setdefault(kind, [])
        entry.append(results[i])
    lines = [
        "# Dynamic oracle: lift and shake (held) vs Ferrari-Canny (epsilon > "
        f"{config.sim.threshold:g}), mu {config.sim.mu:g}",
        "",
        "| object | planner held | transfer held | planner eps ok | transfer eps ok | agreement |",
        "|---|---|---|---|---|---|",
    ]
    csv = ["object,planner_held,planner_total,transfer_held,transfer_total,agreement"]
    summary: dict[str, Any] = {}
    for name, kinds in table.items():
        rows = {k: np.concatenate(v) for k, v in kinds.items()}
        held = {k: int(r[:, 1].sum()) for k, r in rows.items()}
        eps_ok = {k: int((r[:, 0] > config.sim.threshold).sum()) for k, r in rows.items()}
        tot = {k: len(r) for k, r in rows.items()}
        both = np.concatenate(list(rows.values()))
        agree = float(np.mean((both[:, 0] > config.sim.threshold) == (both[:, 1] > 0)))
        lines.append(
            f"| {name} | {held['planner']}/{tot['planner']} | {held['transfer']}/{tot['transfer']} "
            f"| {eps_ok['planner']}/{tot['planner']} | {eps_ok['transfer']}/{tot['transfer']} "
            f"| {100 * agree:.0f}% |"
        )
        csv.append(
            f"{name},{held['planner']},{tot['planner']},{held['transfer']},{tot['transfer']},"
            f"{agree:.4f}"
        )
        summary[name] = {"held": held, "epsilon_success": eps_ok, "total": tot, "agreement": agree}
    write_text_atomic(out / "table_dynamic.md", "\n".join(lines) + "\n")
    write_text_atomic(out / "table_dynamic.csv", "\n".join(csv) + "\n")
    return summary
