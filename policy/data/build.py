"""One run's training arrays (inputs, targets, mask at the robot log's 20 Hz samples), and a dataset's runs.

For a run (a robot log and its Motive take)::

    X[i]    = sensor_inputs(record i)                                  (N, 21) goatd.base.contract.INPUTS order
    Y[i]    = lerp(targets of the take, take time of t_i)              (N, 45) goatd.base.contract.OUTPUTS order
              take time of t_i = t_i + offset − capture start          (offset: policy.data.align)
    mask[i] = all of X[i] and Y[i] finite                              (N,)

t_i is the record's "t", when the sample was taken on the robot's clock. The targets are interpolated linearly
between the two mocap frames around each sample (the velocities are already smoothed, so nothing aliases at
20 Hz); a sample outside the take, or next to a frame with missing targets, gets NaN and mask False; the
interpolated gravity is renormalised to unit length. The rows are the log's own samples: nothing is resampled
on the robot side, since the daemon sees exactly these samples at run time. A log recorded at another rate than
:data:`goatd.base.contract.RATE_HZ` is refused.

Runs stay separate (:class:`RunData`): the estimator is recurrent, and a sequence must never run from one
recording into the next without a reset. Lost samples (gaps in ``seq``) are left as they are; ``seq`` is kept so
a trainer can cut a sequence there.

A dataset directory is what ``goatd data`` writes: ``manifest.json`` listing every run with its split, robot log
and take. :func:`build_split` builds every run of one split, cached in ``<dataset>/.policy-cache/<run>.npz``
keyed by the files' sizes and modification times, the build options and :data:`CACHE_VERSION`, so a training run
re-parses nothing that has not changed. The pipeline never reads a run's ``truth`` file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from goatd.base.contract import GRAVITY_SLICE, N_OUTPUTS, RATE_HZ
from goatd.base.errors import GoatdError
from goatd.base.formats.motive_csv import read_motive_csv
from goatd.base.formats.robot_log import read_robot_log
from goatd.base.formats.sensors import sensors_arrays
from policy.data.align import WINDOW_S, Alignment, align, mocap_start_unix_s
from policy.data.frame import EMA_TIME_CONSTANT_S, MAX_GAP_S, FrameTargets, targets_from_take
from policy.inputs import sensor_inputs

FloatArray = npt.NDArray[np.float64]
PathArg = str | os.PathLike[str]

CACHE_VERSION: Final = 3
"""Bump when anything changes what a build produces, so that old caches are rebuilt."""
CACHE_DIR: Final = ".policy-cache"
RATE_TOLERANCE: Final = 0.1
"""The log's median sample interval may differ from 1/RATE_HZ by this fraction."""
SPLITS: Final = ("train", "test")


class DatasetError(GoatdError):
    """A run or a dataset directory cannot be turned into training arrays."""


@dataclass(frozen=True, slots=True)
class BuildOptions:
    """Everything that changes what a build produces (and so the cache key)."""

    max_gap_s: float = MAX_GAP_S
    ema_time_constant_s: float = EMA_TIME_CONSTANT_S
    window_s: float = WINDOW_S
    prior_offset_s: float = 0.0
    mocap_utc_offset_s: float | None = None
    on_low_confidence: Literal["prior", "raise"] = "prior"
    acceleration_fallback: bool = False
    """Try the acceleration channel where the motion and shape channels are not confident
    (:func:`policy.data.align.align`). Off by default: it places the morphs and the rolling spheres, and the
    estimator trained with them measured worse (README, "The estimator")."""


@dataclass(frozen=True, slots=True, eq=False)
class RunData:
    """One run's aligned arrays and what is known about it."""

    name: str
    split: str
    times_s: FloatArray
    """(N,) robot-clock Unix time of each row (the log's samples)."""
    seq: npt.NDArray[np.int64]
    """(N,) the records' sequence numbers; a jump is a lost sample."""
    inputs: FloatArray
    """(N, 21), NaN where a reading was missing."""
    targets: FloatArray
    """(N, 45), NaN where the take had no valid target."""
    input_valid: npt.NDArray[np.bool_]
    target_valid: npt.NDArray[np.bool_]
    meta: dict[str, Any] = field(default_factory=dict)
    """scenario, kind, label, seed (from the log header's meta), the alignment (:meth:`Alignment.to_dict`), the
    files and the number of rows."""

    @property
    def mask(self) -> npt.NDArray[np.bool_]:
        """(N,) rows usable in a loss: every input and every target finite."""
        return self.input_valid & self.target_valid

    @property
    def alignment(self) -> dict[str, Any]:
        return dict(self.meta.get("alignment", {}))

    def __len__(self) -> int:
        return int(self.times_s.shape[0])


# --- one run ------------------------------------------------------------------------------------------------


def resample_targets(frame: FrameTargets, take_times_s: npt.ArrayLike) -> FloatArray:
    """(N, 45) targets at times on the take's axis, by linear interpolation; NaN outside it or next to a NaN."""
    t = np.asarray(take_times_s, dtype=np.float64)
    ft = frame.times_s
    out = np.full((t.shape[0], N_OUTPUTS), np.nan)
    if ft.shape[0] < 2:
        return out
    idx = np.searchsorted(ft, t, side="right") - 1
    # The last frame itself counts as inside (idx is moved one back so it has a right neighbour).
    idx = np.where(t == ft[-1], ft.shape[0] - 2, idx)
    inside = (idx >= 0) & (idx <= ft.shape[0] - 2)
    lo = np.clip(idx, 0, ft.shape[0] - 2)
    w = ((t - ft[lo]) / (ft[lo + 1] - ft[lo]))[:, None]
    values = frame.targets[lo] + w * (frame.targets[lo + 1] - frame.targets[lo])
    out[inside] = values[inside]
    gravity = out[:, GRAVITY_SLICE]
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, GRAVITY_SLICE] = gravity / np.linalg.norm(gravity, axis=1, keepdims=True)
    return out


def build_run(
    robot_log: PathArg,
    mocap: PathArg,
    *,
    name: str | None = None,
    split: str = "",
    manual_offset_s: float | None = None,
    options: BuildOptions | None = None,
) -> RunData:
    """Read, align and resample one run. Raises :class:`DatasetError` (or the formats' FormatError, the frame's
    FrameError, the alignment's AlignmentError: all GoatdError) when it cannot."""
    opts = options or BuildOptions()
    log = read_robot_log(robot_log)
    records = log.records("sensors")
    if len(records) < 2:
        raise DatasetError(f"{robot_log}: {len(records)} sensors record(s); a run needs at least two")
    arrays = sensors_arrays(records)
    t = arrays["t"]
    if not np.all(np.diff(t) > 0.0):
        raise DatasetError(f"{robot_log}: the sensors records' times are not strictly increasing")
    interval = float(np.median(np.diff(t)))
    if abs(interval * RATE_HZ - 1.0) > RATE_TOLERANCE:
        raise DatasetError(
            f"{robot_log}: sensors at {1.0 / interval:.1f} Hz, the estimator runs at {RATE_HZ:g} Hz; "
            "record at the estimator's rate"
        )
    take = read_motive_csv(mocap)
    frame = targets_from_take(take, max_gap_s=opts.max_gap_s, ema_time_constant_s=opts.ema_time_constant_s)
    start = mocap_start_unix_s(take, log.header, mocap_utc_offset_s=opts.mocap_utc_offset_s)
    alignment: Alignment = align(
        arrays,
        frame,
        start,
        manual_offset_s=manual_offset_s,
        prior_offset_s=opts.prior_offset_s,
        window_s=opts.window_s,
        on_low_confidence=opts.on_low_confidence,
        acceleration_fallback=opts.acceleration_fallback,
    )
    inputs = sensor_inputs(arrays)
    targets = resample_targets(frame, alignment.take_time_s(t))
    header_meta = log.header.meta
    meta: dict[str, Any] = {
        "scenario": header_meta.get("scenario"),
        "kind": header_meta.get("kind"),
        "label": header_meta.get("label"),
        "seed": header_meta.get("seed"),
        "robot_id": log.header.robot_id,
        "robot_log": str(robot_log),
        "mocap": str(mocap),
        "alignment": alignment.to_dict(),
        "log_truncated": log.truncated,
        "ema_alpha": frame.ema_alpha,
    }
    run = RunData(
        name=name or Path(robot_log).name.split(".")[0],
        split=split,
        times_s=t,
        seq=arrays["seq"],
        inputs=inputs,
        targets=targets,
        input_valid=np.all(np.isfinite(inputs), axis=1),
        target_valid=np.all(np.isfinite(targets), axis=1),
        meta=meta,
    )
    run.meta["rows"] = len(run)
    run.meta["valid_rows"] = int(run.mask.sum())
    return run


# --- the cache ----------------------------------------------------------------------------------------------


def _file_key(path: Path) -> list[Any]:
    stat = path.stat()
    return [path.name, stat.st_size, stat.st_mtime_ns]


def cache_key(robot_log: Path, mocap: Path, manual_offset_s: float | None, options: BuildOptions) -> str:
    """SHA-256 over what a build depends on: both files' names, sizes and mtimes, the options, the version."""
    material = {
        "version": CACHE_VERSION,
        "files": [_file_key(robot_log), _file_key(mocap)],
        "manual_offset_s": manual_offset_s,
        "options": {k: getattr(options, k) for k in options.__dataclass_fields__},
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def _save(path: Path, run: RunData, key: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez(
            f,
            key=np.array(key),
            name=np.array(run.name),
            split=np.array(run.split),
            meta=np.array(json.dumps(run.meta, allow_nan=False, default=_json_default)),
            times_s=run.times_s,
            seq=run.seq,
            inputs=run.inputs,
            targets=run.targets,
        )
    os.replace(tmp, path)  # atomic: a concurrent reader sees the old cache or the new one, never half of one


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _load(path: Path, key: str) -> RunData | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            inputs = np.asarray(data["inputs"], dtype=np.float64)
            targets = np.asarray(data["targets"], dtype=np.float64)
            return RunData(
                name=str(data["name"]),
                split=str(data["split"]),
                times_s=np.asarray(data["times_s"], dtype=np.float64),
                seq=np.asarray(data["seq"], dtype=np.int64),
                inputs=inputs,
                targets=targets,
                input_valid=np.all(np.isfinite(inputs), axis=1),
                target_valid=np.all(np.isfinite(targets), axis=1),
                meta=json.loads(str(data["meta"])),
            )
    except (OSError, KeyError, ValueError):
        # A cache is disposable: anything unreadable is rebuilt.
        return None


# --- a dataset ----------------------------------------------------------------------------------------------


def read_manifest(dataset_dir: PathArg) -> dict[str, Any]:
    """The dataset's ``manifest.json``; :class:`DatasetError` when it is missing or not a goatd dataset."""
    path = Path(dataset_dir) / "manifest.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{path}: no manifest (is this a `goatd data` output directory?)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable manifest: {exc}") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("runs"), list):
        raise DatasetError(f"{path}: not a dataset manifest (no 'runs' list)")
    return manifest


def read_offsets(path: PathArg) -> dict[str, float]:
    """A JSON object of manual clock offsets, run name → mocap clock − robot clock in seconds (what a sync tap at
    the start of a take measures); :class:`DatasetError` for anything else, so that a typo is not ignored."""
    try:
        offsets = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable offsets: {exc}") from None
    if not isinstance(offsets, dict):
        raise DatasetError(f"{path}: offsets must be a JSON object of run name -> seconds")
    bad = [
        name
        for name, value in offsets.items()
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value)
    ]
    if bad:
        raise DatasetError(f"{path}: offsets must be finite numbers of seconds; not for {', '.join(sorted(bad))}")
    return {str(name): float(value) for name, value in offsets.items()}


def unknown_offsets(offsets: Mapping[str, float], manifests: Iterable[Mapping[str, Any]]) -> list[str]:
    """The names in ``offsets`` that no run of the manifests has, in any split, sorted: offsets for runs that are
    not there (a typo), which would otherwise be ignored."""
    names = {str(entry.get("name")) for manifest in manifests for entry in manifest["runs"] if isinstance(entry, dict)}
    return sorted(set(offsets) - names)


def build_split(
    dataset_dir: PathArg,
    split: str,
    *,
    manual_offsets_s: Mapping[str, float] | None = None,
    options: BuildOptions | None = None,
    cache: bool = True,
) -> list[RunData]:
    """Every run of ``split`` in the dataset's manifest, in manifest order, from the cache where it is current.

    ``manual_offsets_s`` maps run names to offsets that override the alignment.
    """
    root = Path(dataset_dir)
    opts = options or BuildOptions()
    offsets = dict(manual_offsets_s or {})
    runs: list[RunData] = []
    for entry in read_manifest(root)["runs"]:
        if not isinstance(entry, dict) or entry.get("split") != split:
            continue
        try:
            name = str(entry["name"])
            log_path, mocap_path = root / str(entry["robot_log"]), root / str(entry["mocap"])
        except KeyError as exc:
            raise DatasetError(f"{root / 'manifest.json'}: a run lacks {exc}") from None
        manual = offsets.get(name)
        if manual is not None and not math.isfinite(manual):
            raise DatasetError(f"manual offset for {name} must be finite, got {manual!r}")
        key = cache_key(log_path, mocap_path, manual, opts)
        cached_path = root / CACHE_DIR / f"{name}.npz"
        run = _load(cached_path, key) if cache else None
        if run is None:
            run = build_run(log_path, mocap_path, name=name, split=split, manual_offset_s=manual, options=opts)
            if cache:
                _save(cached_path, run, key)
        runs.append(run)
    return runs


def build_dataset(
    dataset_dir: PathArg,
    *,
    manual_offsets_s: Mapping[str, float] | None = None,
    options: BuildOptions | None = None,
    cache: bool = True,
) -> dict[str, list[RunData]]:
    """:func:`build_split` for the train and test splits."""
    return {
        split: build_split(dataset_dir, split, manual_offsets_s=manual_offsets_s, options=options, cache=cache)
        for split in SPLITS
    }
