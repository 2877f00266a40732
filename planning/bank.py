"""Plan banks: plans for many random configurations of a task, made on a process pool, in one file.

:func:`make_bank` draws ``configs`` scenes from the task's family (``sim.task_family``) with the
bank's seed S, or takes the scenes given, and plans each (``planning.plan_scene``) with its own
seed: configuration i's is the first 31 bits of the state of ``numpy.random.SeedSequence(S,
spawn_key=(i,))`` (:func:`plan_seed`; S's child i, a stream apart from the scenes' draws). The
same S gives the same scenes and the same plans, on any number of workers. A configuration the
planner cannot solve (a :class:`~planning.errors.PlanningError`) is recorded with its one-line
reason and the bank goes on; any other error stops it.

A bank file is one ``.npz`` archive, readable with numpy alone (no pickle), written atomically:

- ``bank``: a 0-d unicode array holding one JSON object: ``format`` (``fvrs-plan-bank``),
  ``version`` (1), ``task``, ``seed`` (S), ``family`` (the bounds the scenes were drawn in,
  ``TaskFamily.to_dict``; null for scenes given), ``configs`` (N), ``workers``, ``wall_s``
  (the whole bank's time), and ``entries``: N objects, one per configuration in order, each with
  ``index``, ``seed`` (the plan's), ``status`` (``ok`` or ``failed``), ``reason`` (the planner's
  one-line reason; null when ok), ``time_s`` (planning time), ``length`` (L, 0 when failed),
  ``scene`` (``Scene.to_dict``) and, when ok, ``plan``: the plan file's metadata
  (``planning.plan``) but its scene;
- ``states``: float64, (sum of the L) x D, every plan's states one after another;
- ``offsets``: int64, N + 1: configuration i's states are ``states[offsets[i]:offsets[i + 1]]``
  (none for a failed one), ``offsets[0] = 0`` and ``offsets[N]`` the number of states;
- ``joint_velocities`` (Panda tasks only): float64, (sum of the L) x 7, rows as ``states``'.

``PlanBank.load`` checks all of it and rebuilds every plan with ``Plan.from_arrays`` (which
validates it as ``Plan.load`` does); a malformed file is a :class:`BankError` naming the file and
the problem.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import json
import logging
import math
import multiprocessing as mp
import os
import re
import signal
import statistics
import time
import zipfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from planning.errors import PlanningError
from planning.plan import Plan, PlanError
from sim.atomic_file import atomic_open
from sim.errors import ConfigError, FvrsError
from sim.layout import LAYOUTS
from sim.panda_layout import PANDA_LAYOUTS, PANDA_TASKS
from sim.panda_scene import PandaScene
from sim.processes import die_with_parent
from sim.scene import Scene
from sim.task_family import FAMILIES, TaskFamily, sample_scenes, task_family

logger = logging.getLogger(__name__)

BANK_FORMAT: Final = "fvrs-plan-bank"
BANK_VERSION: Final = 1
_ARRAYS: Final = ("bank", "states", "offsets")  # "bank" first: a reader tells a bank by its first member
_ENTRY_FIELDS: Final = ("index", "seed", "status", "reason", "time_s", "length", "scene")
_BANK_FIELDS: Final = ("format", "version", "task", "seed", "configs", "entries")
N_JOINTS: Final = 7
POLL_S: Final = 0.5  # how often the parent looks at its workers (and sees a Ctrl-C)

AnyScene = Scene | PandaScene


class BankError(ConfigError):
    """A plan bank file (or value) that cannot be used; the message names the file and the problem."""


class WorkerDiedError(FvrsError, RuntimeError):
    """A planning worker process died (killed, out of memory, a crash in a planning library)."""


@dataclass
class BankEntry:
    """One configuration of a bank: its scene, its plan's seed, and the plan or why there is none."""

    index: int
    scene: AnyScene
    seed: int
    plan: Plan | None = None
    reason: str | None = None
    time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.plan is not None

    @property
    def status(self) -> str:
        return "ok" if self.ok else "failed"

    @property
    def length(self) -> int:
        """The plan's length L (0 for a configuration without a plan)."""
        return len(self.plan) if self.plan is not None else 0

    def metadata(self) -> dict[str, Any]:
        """The entry's JSON object in the bank file (the module docstring)."""
        out: dict[str, Any] = {
            "index": self.index,
            "seed": self.seed,
            "status": self.status,
            "reason": self.reason,
            "time_s": round(self.time_s, 6),
            "length": self.length,
            "scene": self.scene.to_dict(),
        }
        if self.plan is not None:
            meta = self.plan.metadata()
            del meta["scene"]
            out["plan"] = meta
        return out


ProgressFn = Callable[[int, int, BankEntry], None]  # (configurations done, of all, the one just done)


@dataclass
class PlanBank:
    """Plans for the configurations of one task (``entries``, in order), and how they were made."""

    task: str
    seed: int
    entries: list[BankEntry]
    family: dict[str, Any] | None = None
    workers: int = 1
    wall_s: float = 0.0

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def plans(self) -> list[Plan]:
        """The plans of the configurations planned, in configuration order."""
        return [e.plan for e in self.entries if e.plan is not None]

    @property
    def failures(self) -> list[BankEntry]:
        """The configurations the planner could not solve (each with its ``reason``)."""
        return [e for e in self.entries if not e.ok]

    @property
    def scenes(self) -> list[AnyScene]:
        return [e.scene for e in self.entries]

    # -- summary -------------------------------------------------------------------
    def failure_reasons(self, most: int = 3) -> list[tuple[int, str]]:
        """The ``most`` commonest reasons of the failures, as (count, reason); reasons that differ only in
        their numbers count as one (the first of them shown)."""
        groups: collections.Counter[str] = collections.Counter()
        first: dict[str, str] = {}
        for e in self.failures:
            reason = e.reason or "?"
            key = _without_numbers(reason)
            groups[key] += 1
            first.setdefault(key, reason)
        return [(n, first[key]) for key, n in groups.most_common(most)]

    def summary_lines(self) -> list[str]:
        """Lines describing the bank: counts, lengths, times and the commonest failure reasons."""
        n, planned = len(self.entries), self.plans
        times = [e.time_s for e in self.entries]
        median = statistics.median(times) if times else 0.0
        made = "scenes given" if self.family is None else f"the {self.task} family, seed {self.seed}"
        lines = [
            f"plan bank of {self.task}: {n} configuration(s) ({made}): {len(planned)} planned, "
            f"{n - len(planned)} failed; {self.wall_s:.1f} s in all on {self.workers} worker(s), median "
            f"{median:.3f} s per plan"
        ]
        if planned:
            lengths = [len(p) for p in planned]
            lines.append(
                f"plan lengths L = {min(lengths)}..{max(lengths)} states (median {statistics.median(lengths):g})"
            )
        reasons = self.failure_reasons()
        if reasons:
            more = len(self.failures) - sum(c for c, _ in reasons)
            lines.append(
                "failures: "
                + "; ".join(f"{c} x {r}" for c, r in reasons)
                + (f"; {more} other(s)" if more else "")
            )
        return lines

    # -- files ---------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """The ``bank`` JSON object of the file (the module docstring)."""
        return {
            "format": BANK_FORMAT,
            "version": BANK_VERSION,
            "task": self.task,
            "seed": self.seed,
            "family": self.family,
            "configs": len(self.entries),
            "workers": self.workers,
            "wall_s": round(self.wall_s, 6),
            "entries": [e.metadata() for e in self.entries],
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's arrays: ``bank`` (JSON), ``states``, ``offsets`` and, for a Panda task,
        ``joint_velocities``."""
        width = len({**LAYOUTS, **PANDA_LAYOUTS}[self.task])
        states = [e.plan.states for e in self.entries if e.plan is not None]
        offsets = np.zeros(len(self.entries) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum([e.length for e in self.entries])
        out = {
            "bank": np.array(json.dumps(self.metadata(), sort_keys=True)),
            "states": np.concatenate(states) if states else np.zeros((0, width)),
            "offsets": offsets,
        }
        if self.task in PANDA_TASKS:
            v = [_joint_velocities(e.plan) for e in self.entries if e.plan is not None]
            out["joint_velocities"] = np.concatenate(v) if v else np.zeros((0, N_JOINTS))
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write the bank to ``path`` (.npz) atomically: a temporary file beside it, then a rename."""
        path = Path(path)
        arrays: dict[str, Any] = self.arrays()
        with atomic_open(path, "wb") as f:
            np.savez_compressed(f, **arrays)  # "bank" first (dicts keep their order)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> PlanBank:
        """Read and validate a bank file; a :class:`BankError` names the file and the problem otherwise."""
        path = Path(path)
        arrays = _read_arrays(path)
        where = str(path)
        meta = _bank_metadata(arrays["bank"], where)
        task = meta["task"]
        states, offsets = _checked_arrays(arrays, task, len(meta["entries"]), where)
        velocities = arrays.get("joint_velocities")
        entries = []
        for i, e in enumerate(meta["entries"]):
            a, b = int(offsets[i]), int(offsets[i + 1])
            v = velocities[a:b] if velocities is not None else None
            entries.append(_entry(e, i, states[a:b], v, task, f"{where}: configuration {i}"))
        return cls(
            task=task,
            seed=meta["seed"],
            entries=entries,
            family=meta.get("family"),
            workers=int(meta.get("workers") or 1),
            wall_s=float(meta.get("wall_s") or 0.0),
        )


def _joint_velocities(plan: Plan) -> np.ndarray:
    if plan.joint_velocities is None:
        raise PlanError(f"a {plan.task} plan without its joint trajectory cannot go into a bank")
    return plan.joint_velocities


def _without_numbers(text: str) -> str:
    return re.sub(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", text)


# -- reading -------------------------------------------------------------------------------
def is_bank_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` looks like a bank file (an .npz whose first member, or any member, is ``bank``),
    truncated or not; a plain plan file is not."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        return False
    if head[:4] != b"PK\x03\x04":
        return False
    n = int.from_bytes(head[26:28], "little")
    if head[30 : 30 + n] == b"bank.npy":
        return True
    try:
        with zipfile.ZipFile(path) as z:
            return "bank.npy" in z.namelist()
    except (OSError, zipfile.BadZipFile, ValueError):
        return False


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    """The bank file's arrays; a BankError if it is missing, no .npz, unreadable or lacks one."""
    if not path.is_file():
        raise BankError(f"{path}: no such plan bank file")
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic != b"PK\x03\x04":
            raise BankError(
                f"{path}: not a plan bank (expected an .npz archive as `fvrs plan-bank` writes; it starts "
                f"with {magic!r})"
            )
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            missing = [k for k in _ARRAYS if k not in keys]
            if missing:
                raise BankError(
                    f"{path}: not a plan bank: it lacks the array(s) {', '.join(missing)} (found "
                    f"{', '.join(sorted(keys)) or 'none'})"
                )
            return {k: np.array(z[k]) for k in keys}
    except BankError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise BankError(f"{path}: unreadable plan bank ({type(e).__name__}: {e})") from None


def _bank_metadata(array: np.ndarray, where: str) -> dict[str, Any]:
    """The ``bank`` array's JSON object, its format, version and fields checked."""
    if array.shape != () or array.dtype.kind != "U":
        raise BankError(
            f"{where}: array bank must hold one JSON text, got dtype {array.dtype} shape {array.shape}"
        )
    try:
        meta = json.loads(str(array))
    except json.JSONDecodeError as e:
        raise BankError(f"{where}: the bank's metadata is not valid JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != BANK_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise BankError(f"{where}: not a plan bank (format {got!r}, expected {BANK_FORMAT!r})")
    version = meta.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise BankError(f"{where}: bank format version must be a positive integer, got {version!r}")
    if version > BANK_VERSION:
        raise BankError(
            f"{where}: bank format version {version} is newer than this fvrs reads ({BANK_VERSION}); upgrade fvrs"
        )
    missing = [k for k in _BANK_FIELDS if k not in meta]
    if missing:
        raise BankError(f"{where}: the bank's metadata lacks the field(s) {', '.join(missing)}")
    if meta["task"] not in FAMILIES:
        raise BankError(f"{where}: unknown task {meta['task']!r}: expected one of {', '.join(FAMILIES)}")
    if not _is_int(meta["seed"]) or meta["seed"] < 0:
        raise BankError(f"{where}: the bank's seed must be an integer >= 0, got {meta['seed']!r}")
    for name, ok, expected in (
        ("family", meta.get("family") is None or isinstance(meta.get("family"), dict), "an object or null"),
        ("workers", _is_int(meta.get("workers", 1)) and meta.get("workers", 1) >= 1, "an integer >= 1"),
        ("wall_s", _is_number(meta.get("wall_s", 0.0)) and meta.get("wall_s", 0.0) >= 0, "seconds >= 0"),
    ):
        if not ok:
            raise BankError(f"{where}: the bank's field {name}: expected {expected}, got {meta.get(name)!r}")
    entries = meta["entries"]
    if not isinstance(entries, list) or not _is_int(meta["configs"]) or len(entries) != meta["configs"]:
        raise BankError(
            f"{where}: the bank says {meta['configs']!r} configurations but lists "
            f"{len(entries) if isinstance(entries, list) else entries!r} entries"
        )
    return meta


def _checked_arrays(
    arrays: dict[str, np.ndarray], task: str, n: int, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """``states`` and ``offsets``, their shapes and types checked against the task and ``n`` entries."""
    states, offsets = arrays["states"], arrays["offsets"]
    width = len({**LAYOUTS, **PANDA_LAYOUTS}[task])
    if states.ndim != 2 or states.shape[1] != width or states.dtype.kind != "f":
        raise BankError(
            f"{where}: states must be a float array of {width} columns (the {task} layout), got dtype "
            f"{states.dtype} shape {states.shape}"
        )
    if offsets.shape != (n + 1,) or offsets.dtype.kind not in "iu":
        raise BankError(
            f"{where}: offsets must be {n + 1} integers (one more than the configurations), got dtype "
            f"{offsets.dtype} shape {offsets.shape}"
        )
    if offsets[0] != 0 or np.any(np.diff(offsets) < 0) or offsets[-1] != len(states):
        raise BankError(
            f"{where}: offsets must rise from 0 to the {len(states)} states, got {offsets[0]}..{offsets[-1]}"
            + (" and a decrease" if np.any(np.diff(offsets) < 0) else "")
        )
    velocities = arrays.get("joint_velocities")
    if task in PANDA_TASKS and (
        velocities is None or velocities.shape != (len(states), N_JOINTS) or velocities.dtype.kind != "f"
    ):
        got = "none" if velocities is None else f"dtype {velocities.dtype} shape {velocities.shape}"
        raise BankError(
            f"{where}: a {task} bank needs joint_velocities, a float array of {len(states)} x {N_JOINTS}, got {got}"
        )
    if task not in PANDA_TASKS and velocities is not None:
        raise BankError(f"{where}: a {task} bank has no arm joints, but it carries joint_velocities")
    return states, offsets


def _entry(
    meta: Any, index: int, states: np.ndarray, velocities: np.ndarray | None, task: str, where: str
) -> BankEntry:
    """One configuration rebuilt from its JSON object and its rows of the arrays, all of it checked."""
    if not isinstance(meta, dict):
        raise BankError(f"{where}: expected a JSON object, got {meta!r}")
    missing = [k for k in _ENTRY_FIELDS if k not in meta]
    if missing:
        raise BankError(f"{where}: lacks the field(s) {', '.join(missing)}")
    _check_entry_fields(meta, index, len(states), where)
    scene = _entry_scene(meta["scene"], task, where)
    entry = BankEntry(
        index=index, scene=scene, seed=meta["seed"], reason=meta["reason"], time_s=float(meta["time_s"])
    )
    if meta["status"] == "failed":
        return entry
    plan_meta = meta.get("plan")
    if not isinstance(plan_meta, dict):
        raise BankError(f"{where}: status ok, but no plan metadata (an object) is given")
    try:
        plan = Plan.from_arrays(
            states, {**plan_meta, "scene": meta["scene"]}, where=where, joint_velocities=velocities
        )
    except PlanError as e:
        raise BankError(str(e)) from None
    if plan.seed != entry.seed:
        raise BankError(f"{where}: the plan's seed {plan.seed!r} is not the configuration's {entry.seed}")
    entry.plan = plan
    return entry


def _check_entry_fields(meta: dict[str, Any], index: int, rows: int, where: str) -> None:
    """Raise a BankError naming the first field of an entry that has the wrong value."""
    status, reason, length = meta["status"], meta["reason"], meta["length"]
    checks = (
        ("index", meta["index"] == index and _is_int(meta["index"]), f"{index}"),
        ("seed", _is_int(meta["seed"]) and meta["seed"] >= 0, "an integer >= 0"),
        ("status", status in ("ok", "failed"), "ok or failed"),
        ("time_s", _is_number(meta["time_s"]) and meta["time_s"] >= 0, "a number of seconds >= 0"),
        ("length", _is_int(length) and length == rows, f"{rows} (its rows of states)"),
        (
            "reason",
            bool(isinstance(reason, str) and reason) if status == "failed" else reason is None,
            "the failure's reason" if status == "failed" else "null (it has a plan)",
        ),
    )
    for name, ok, expected in checks:
        if not ok:
            raise BankError(f"{where}: field {name}: expected {expected}, got {meta[name]!r}")
    if (status == "ok") != (length > 0):
        raise BankError(f"{where}: status {status} with {length} states")


def _entry_scene(d: Any, task: str, where: str) -> AnyScene:
    if not isinstance(d, dict):
        raise BankError(f"{where}: field scene: expected an object (the scene description), got {d!r}")
    try:
        scene: AnyScene = PandaScene.from_dict(d) if task in PANDA_TASKS else Scene.from_dict(d)
    except FvrsError as e:
        raise BankError(f"{where}: {e}") from None
    if scene.task != task:
        raise BankError(f"{where}: the scene is for task {scene.task!r}, the bank's is {task!r}")
    return scene


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


# -- making ------------------------------------------------------------------------------
def planned_configurations(
    bank: PlanBank | str | os.PathLike | Sequence[Plan],
) -> tuple[list[Plan], list[int]]:
    """The planned configurations of ``bank`` (a bank file, a :class:`PlanBank` or a list of plans) and their
    indices in it (a list's: 0..n-1); a one-line ConfigError for anything else, or no planned configuration.
    Which tasks the plans are of is the caller's to check."""
    if isinstance(bank, str | os.PathLike):
        bank = PlanBank.load(bank)
    if isinstance(bank, PlanBank):
        pairs = [(e.plan, e.index) for e in bank.entries if e.plan is not None]
    else:
        pairs = [(p, i) for i, p in enumerate(bank)]
        bad = [p for p, _ in pairs if not isinstance(p, Plan)]
        if bad:
            raise ConfigError(
                f"bank: expected a plan bank file, a PlanBank or a list of plans, got a {type(bad[0]).__name__}"
            )
    if not pairs:
        raise ConfigError("bank: no planned configuration in it")
    return [p for p, _ in pairs], [i for _, i in pairs]


def plan_seed(seed: int, index: int) -> int:
    """The plan seed of configuration ``index`` of a bank of seed ``seed`` (the module docstring)."""
    state = np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, np.uint32)[0]
    return int(state) >> 1  # OMPL takes seed + 1 as a 32-bit number


def plan_configuration(scene: AnyScene, seed: int) -> tuple[Plan | None, str | None, float]:
    """Plan ``scene`` with ``seed``: (the plan, None, seconds), or (None, the planner's one-line reason,
    seconds) when the planner finds none. Other errors propagate."""
    from planning.planner import plan_scene

    t = time.perf_counter()
    try:
        plan = plan_scene(scene, seed=seed)
    except PlanningError as e:
        return None, " ".join(str(e).split()) or type(e).__name__, time.perf_counter() - t
    return plan, None, time.perf_counter() - t


def make_bank(
    task: str,
    configs: int | None = None,
    seed: int = 0,
    workers: int | None = None,
    progress: ProgressFn | None = None,
    *,
    scenes: Sequence[AnyScene] | None = None,
    family: TaskFamily | None = None,
    noise_p: float | None = None,
) -> PlanBank:
    """Plan ``configs`` random configurations of ``task`` (its family's, or ``family``'s, drawn with
    ``seed``), or the ``scenes`` given instead (then ``configs`` may be left out), on ``workers``
    processes (default: one per core; 1 plans in this process).

    Configuration i is planned with :func:`plan_seed` (``seed``, i). ``progress(done, total, entry)``
    is called in this process as each configuration is done (in the order they finish). A
    configuration the planner cannot solve is recorded with its reason (``PlanBank.failures``).
    ``noise_p`` sets every scene's probability of a random step (the plans are noise-free either way:
    it is the noise the bank's envs run with).
    """
    t0 = time.perf_counter()
    _check_seed(seed)
    seed = int(seed)
    n_workers = _worker_count(workers)
    fam = family if family is not None else task_family(task)
    if scenes is None:
        if configs is None:
            raise ConfigError("a plan bank needs a number of configurations or the scenes to plan")
        scene_list = sample_scenes(task, configs, seed, family=fam)
    else:
        scene_list = _given_scenes(task, configs, scenes)
    if noise_p is not None:
        if (
            isinstance(noise_p, bool)
            or not isinstance(noise_p, int | float)
            or not 0.0 <= float(noise_p) <= 1.0
        ):
            raise ConfigError(f"noise: expected a probability in [0, 1], got {noise_p!r}")
        scene_list = [dataclasses.replace(s, noise_p=float(noise_p)) for s in scene_list]
    jobs = [(i, s, plan_seed(seed, i)) for i, s in enumerate(scene_list)]
    entries: list[BankEntry | None] = [None] * len(jobs)
    count = [0]

    def finished(entry: BankEntry) -> None:
        entries[entry.index] = entry
        count[0] += 1
        if not entry.ok:
            logger.info("configuration %d: no plan: %s", entry.index, entry.reason)
        if progress is not None:
            progress(count[0], len(entries), entry)

    if n_workers == 1 or len(jobs) == 1:
        for job in jobs:
            finished(_plan_job(*job))
    else:
        _plan_on_pool(jobs, n_workers, finished)
    done = [e for e in entries if e is not None]
    return PlanBank(
        task=task,
        seed=seed,
        entries=done,
        family=fam.to_dict() if scenes is None else None,
        workers=min(n_workers, len(jobs)),
        wall_s=time.perf_counter() - t0,
    )


def _given_scenes(task: str, configs: int | None, scenes: Sequence[AnyScene]) -> list[AnyScene]:
    out = list(scenes)
    if not out:
        raise ConfigError("a plan bank needs at least one scene")
    if configs is not None and configs != len(out):
        raise ConfigError(f"configs {configs} but {len(out)} scenes are given")
    for i, s in enumerate(out):
        if s.task != task:
            raise ConfigError(f"scene {i} is of task {s.task!r}, the bank's is {task!r}")
        s.validate()
    return out


def _check_seed(seed: Any) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")


def _worker_count(workers: int | None) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers: expected an integer >= 1, got {workers!r}")
    return workers


def _plan_job(index: int, scene: AnyScene, seed: int) -> BankEntry:
    plan, reason, seconds = plan_configuration(scene, seed)
    return BankEntry(index=index, scene=scene, seed=seed, plan=plan, reason=reason, time_s=seconds)


def _init_worker(parent_pid: int, tasks: tuple[str, ...]) -> None:
    """A pool worker: Ctrl-C is the parent's to handle, it exits when the parent dies, and the planners are
    imported before the first plan is timed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)
    import planning.planner  # noqa: F401

    if any(t in PANDA_TASKS for t in tasks):
        import planning.panda_planner  # noqa: F401


def _plan_on_pool(
    jobs: list[tuple[int, AnyScene, int]], workers: int, finished: Callable[[BankEntry], None]
) -> None:
    """Run the jobs on a spawn-context pool of ``workers`` processes, handing each entry to ``finished``."""
    ctx = mp.get_context("spawn")  # fork would copy the parent's libraries' state; spawn starts clean
    tasks = tuple(sorted({s.task for _, s, _ in jobs}))
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(os.getpid(), tasks),
    )
    with _ending(pool) as futures:
        for job in jobs:
            futures[pool.submit(_plan_job, *job)] = job[0]
        while futures:
            done, _ = wait(list(futures), timeout=POLL_S, return_when=FIRST_COMPLETED)
            for fut in done:
                index = futures.pop(fut)
                try:
                    entry = fut.result()
                except BrokenProcessPool:
                    raise WorkerDiedError(
                        f"a planning worker died while planning configuration {index} or another (killed, out "
                        "of memory or a crash in a planning library)"
                    ) from None
                finished(entry)


@contextlib.contextmanager
def _ending(pool: ProcessPoolExecutor) -> Iterator[dict[Future, int]]:
    """The pool's futures for the ``with`` block; on any error (Ctrl-C among them) the pending ones are
    cancelled and the workers ended at once, else the pool is shut down."""
    futures: dict[Future, int] = {}
    try:
        yield futures
    except BaseException:
        for fut in futures:
            fut.cancel()
        # ProcessPoolExecutor has no public way to end running workers (Python 3.14 adds terminate_workers).
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for proc in processes:
            if proc.is_alive():
                proc.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
