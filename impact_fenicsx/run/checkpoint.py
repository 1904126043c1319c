"""Checkpoints: the whole state of a run on disk, written atomically, and a resume that continues it exactly.

A checkpoint is a folder `checkpoint/` in the run folder, of plain data only (JSON and npz, never a pickle: a
run folder from someone else must not run their code when resumed):

* rank{r}.npz, one a rank: each body's nodal state vectors (values by node, keyed by the node coordinates, so
  that a resumed run may partition the mesh differently) and its quadrature-point state (keyed by the
  quadrature point coordinates);
* monitors.json and monitors.npz: the monitors' states (`extra`, rank 0's), their arrays in the npz;
* meta.json, written last: the loop state, the ledger, the warnings, the timers, the scene digest, the mesh
  key, and the size and SHA-256 of every other file.

It is written to checkpoint.tmp and renamed over the old one; a write that fails (on any rank) removes
checkpoint.tmp and raises OutputError on every rank, the last complete checkpoint kept. A resume checks each
file against meta.json before reading it (np.load with allow_pickle=False), and a missing, truncated or
corrupt file ends it with CheckpointError naming the file, on every rank alike (parallel.agree). Collective.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import CheckpointError, OutputError
from ..parallel import agree, on_every_rank, on_rank0

FORMAT_VERSION = 3  # 3: monitors.json/npz and the file table (2 kept the monitors in a pickle)
DIGEST_EXCLUDES = ("output", "time.end")  # what may differ between the interrupted and the resumed run
MONITORS_JSON, MONITORS_NPZ = "monitors.json", "monitors.npz"


# ------------------------------------------------------------------------------ plain data for the monitors
def encode(obj, arrays: dict[str, np.ndarray]):
    """`obj` (dicts, lists, tuples, numbers, strings, None and numeric arrays) as JSON data; the arrays go into
    `arrays` (for an npz) and are named in their place (a list of like arrays as one). Tuples and dicts with
    keys other than strings are marked, so that `decode` gives back an equal object. TypeError for anything
    else."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("cannot store an object array in a checkpoint")
        name = f"a{len(arrays)}"
        arrays[name] = obj
        return {"$array": name}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, tuple):
        return {"$tuple": [encode(v, arrays) for v in obj]}
    if isinstance(obj, list):
        if len(obj) > 1 and all(isinstance(v, np.ndarray) and not v.dtype.hasobject and v.shape == obj[0].shape
                                and v.dtype == obj[0].dtype for v in obj):
            name = f"a{len(arrays)}"  # a history of like arrays (the pressure at each sample): one array
            arrays[name] = np.stack(obj)
            return {"$rows": name}
        return [encode(v, arrays) for v in obj]
    if isinstance(obj, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in obj):
            return {k: encode(v, arrays) for k, v in obj.items()}
        return {"$items": [[encode(k, arrays), encode(v, arrays)] for k, v in obj.items()]}
    raise TypeError(f"cannot store a {type(obj).__name__} in a checkpoint")


def decode(data, arrays: dict[str, np.ndarray]):
    """The object `encode` was given; KeyError for an array that is not in `arrays`."""
    if isinstance(data, list):
        return [decode(v, arrays) for v in data]
    if isinstance(data, dict):
        if len(data) == 1:
            (tag, value), = data.items()
            if tag == "$array":
                return arrays[value]
            if tag == "$rows":
                return list(arrays[value])
            if tag == "$tuple":
                return tuple(decode(v, arrays) for v in value)
            if tag == "$items":
                return {_hashable(decode(k, arrays)): decode(v, arrays) for k, v in value}
        return {k: decode(v, arrays) for k, v in data.items()}
    return data


def _hashable(key):
    if isinstance(key, (list, dict, np.ndarray)):
        raise ValueError(f"a dict key of a {type(key).__name__}")
    return key


# ------------------------------------------------------------------------------------------------ writing
def _owned_state(body) -> dict[str, np.ndarray]:
    """A body's nodal state vectors by node, its node coordinates and its quadrature state, owned part."""
    bs = body.kin.block_size
    out = {f"{body.name}.{name}": vec.array_r.reshape(-1, bs).copy()
           for name, vec in body.scheme.state_vectors().items()}
    out[f"{body.name}._coordinates"] = body.owned_node_coordinates()
    qs = getattr(body, "quadrature_state", None)
    if qs is not None:
        for name, arr in qs.arrays().items():
            out[f"{body.name}.q.{name}"] = arr.copy()
        out[f"{body.name}.q._coordinates"] = qs.coordinates()
    return out


def _file_entry(path: Path) -> dict:
    """{"bytes", "sha256"} of a file, as meta.json lists it."""
    data = path.read_bytes()
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def save_checkpoint(sim, folder: Path, extra: dict | None = None) -> None:
    """Write the state of `sim` atomically to folder/checkpoint; `extra` (rank 0's is written) is plain data
    for `encode`: the monitors' states. Collective."""
    final = folder / "checkpoint"
    tmp = folder / "checkpoint.tmp"
    comm = sim.comm

    def fresh_tmp():
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)

    on_rank0(comm, fresh_tmp)
    try:
        _write_checkpoint(sim, folder, tmp, final, extra)
    except OutputError:  # raised on every rank alike (on_rank0, on_every_rank): give the space back
        on_rank0(comm, shutil.rmtree, tmp, ignore_errors=True)
        raise


def _write_checkpoint(sim, folder: Path, tmp: Path, final: Path, extra: dict | None) -> None:
    comm = sim.comm
    arrays = {}
    for body in sim.bodies:
        arrays.update(_owned_state(body))

    def write_rank():
        path = tmp / f"rank{comm.rank}.npz"
        np.savez(path, **arrays)
        return _file_entry(path)

    entries = comm.allgather(on_every_rank(comm, write_rank))
    st = dataclasses.asdict(sim.state)
    st["lam"] = sim.state.lam.tolist()
    st["g"] = sim.state.g.tolist()
    meta = {"version": FORMAT_VERSION, "scene_digest": sim.scene.digest(exclude=DIGEST_EXCLUDES),
            "mesh_key": sim.mesh_parameters.key(), "ranks": comm.size, "state": st,
            "ledger": sim.ledger.state(), "warnings": sim.warnings, "timers": sim.timers.state(),
            "bodies": [b.name for b in sim.bodies],
            "files": {f"rank{r}.npz": e for r, e in enumerate(entries)}}

    def finish():
        monitor_arrays: dict[str, np.ndarray] = {}
        (tmp / MONITORS_JSON).write_text(json.dumps(encode(extra or {}, monitor_arrays)))
        np.savez(tmp / MONITORS_NPZ, **monitor_arrays)
        for name in (MONITORS_JSON, MONITORS_NPZ):
            meta["files"][name] = _file_entry(tmp / name)
        (tmp / "meta.json").write_text(json.dumps(meta))
        old = folder / "checkpoint.old"
        shutil.rmtree(old, ignore_errors=True)
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)

    on_rank0(comm, finish)


# ------------------------------------------------------------------------------------------------ reading
def _checked_bytes(path: Path, entry) -> bytes:
    """The bytes of a checkpoint file, checked against its meta.json entry; CheckpointError naming it."""
    try:
        size, digest = int(entry["bytes"]), str(entry["sha256"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"cannot resume from {path.parent}: meta.json lists no size and SHA-256 of "
                              f"{path.name}") from exc
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise CheckpointError(f"cannot resume: {path} is missing") from exc
    except OSError as exc:
        raise CheckpointError(f"cannot read {path}: {exc.strerror or exc}") from exc
    if len(data) != size:
        raise CheckpointError(f"cannot resume: {path} has {len(data)} bytes, the checkpoint wrote {size} "
                              "(truncated or replaced)")
    if hashlib.sha256(data).hexdigest() != digest:
        raise CheckpointError(f"cannot resume: {path} is not the file the checkpoint wrote (its SHA-256 "
                              "differs: corrupt or replaced)")
    return data


def read_npz(path: Path, entry) -> dict[str, np.ndarray]:
    """The arrays of a checkpoint npz, checked against its meta.json entry and loaded without pickle
    (allow_pickle=False: an object array is refused). CheckpointError naming the file."""
    import io
    import zipfile

    data = _checked_bytes(path, entry)
    try:
        npz = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise CheckpointError(f"cannot read {path}: not an npz archive")
        with npz:
            return {k: npz[k] for k in npz.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise CheckpointError(f"cannot resume: {path} holds pickled data, which a resume never loads (it "
                                  "could run any code)") from exc
        raise CheckpointError(f"cannot read {path}: {exc}") from exc
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"cannot read {path}: {type(exc).__name__}: {exc} (truncated or corrupt)") from exc


def _read_json(path: Path, entry=None):
    """A checkpoint JSON file (checked against its meta.json entry when given); CheckpointError naming it."""
    try:
        text = _checked_bytes(path, entry).decode() if entry is not None else path.read_text()
        return json.loads(text)
    except FileNotFoundError as exc:
        raise CheckpointError(f"cannot resume: {path} is missing") from exc
    except (OSError, ValueError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise CheckpointError(f"cannot read {path}: {exc} (truncated or corrupt)") from exc


def _match(keys_saved: np.ndarray, keys_mine: np.ndarray, what: str, path: Path) -> np.ndarray:
    """Row of each of my coordinates among the saved ones (the same floats: both runs read the same mesh)."""
    def rows(a: np.ndarray) -> np.ndarray:  # one opaque key per row, of any width (2D: r, z; 3D: x, y, z)
        a = np.ascontiguousarray(a)
        return a.view(np.dtype((np.void, a.itemsize * a.shape[1]))).ravel()

    keys = rows(keys_saved)
    order = np.argsort(keys)
    mine = rows(keys_mine)
    pos = np.minimum(np.searchsorted(keys[order], mine), len(keys) - 1)
    if not np.array_equal(keys[order][pos], mine):
        raise CheckpointError(f"cannot resume from {path}: its {what} are not those of this mesh")
    return order[pos]


def _read(sim, path: Path) -> tuple[dict, list[dict], dict]:
    """meta.json, the rank files and the monitors' state, each checked; CheckpointError naming the file."""
    comm = sim.comm
    meta = _read_json(path / "meta.json")
    if not isinstance(meta, dict):
        raise CheckpointError(f"cannot read {path / 'meta.json'}: not a checkpoint's meta.json")
    problems = []
    if meta.get("version") != FORMAT_VERSION:
        problems.append(f"it is of format {meta.get('version', 1)}, this version reads {FORMAT_VERSION}")
    elif meta.get("scene_digest") != sim.scene.digest(exclude=DIGEST_EXCLUDES):
        problems.append("the scene differs from the one the checkpoint was written with")
    elif meta.get("mesh_key") != sim.mesh_parameters.key():
        problems.append(f"the mesh differs (checkpoint {meta.get('mesh_key')}, now {sim.mesh_parameters.key()})")
    elif meta.get("ranks") != comm.size:
        problems.append(f"the checkpoint was written by {meta.get('ranks')} ranks, this run has {comm.size}")
    if problems:
        raise CheckpointError(f"cannot resume from {path}: " + "; ".join(problems))
    files = meta.get("files")
    if not isinstance(files, dict):
        raise CheckpointError(f"cannot read {path / 'meta.json'}: it lists no files")
    # every rank reads all rank files and picks its own nodes and points by their coordinates
    parts = [read_npz(path / f"rank{r}.npz", files.get(f"rank{r}.npz")) for r in range(comm.size)]
    npz = path / MONITORS_NPZ
    monitor_arrays = read_npz(npz, files.get(MONITORS_NPZ))
    monitors = _read_json(path / MONITORS_JSON, files.get(MONITORS_JSON))
    try:
        extra = decode(monitors, monitor_arrays)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"cannot read {path / MONITORS_JSON}: it names an array {exc} that {npz.name} "
                              "lacks, or is malformed") from exc
    if not isinstance(extra, dict):
        raise CheckpointError(f"cannot read {path / MONITORS_JSON}: not a monitors' state")
    return meta, parts, extra


def _restore_bodies(sim, path: Path, parts: list[dict]) -> None:
    """Every body's state from the rank files, matched by coordinates (this rank's nodes and points)."""
    for r, p in enumerate(parts):
        for body in sim.bodies:
            for key in (f"{body.name}._coordinates", *(f"{body.name}.{v}" for v in body.scheme.state_vectors())):
                if key not in p:
                    raise CheckpointError(f"cannot resume: {path / f'rank{r}.npz'} holds no array {key!r}")
    for body in sim.bodies:
        name = body.name
        rows = _match(np.concatenate([p[f"{name}._coordinates"] for p in parts]), body.owned_node_coordinates(),
                      f"{name} nodes", path)
        for vec_name, vec in body.scheme.state_vectors().items():
            vec.array[:] = np.concatenate([p[f"{name}.{vec_name}"] for p in parts])[rows].ravel()
        qs = getattr(body, "quadrature_state", None)
        if qs is not None:
            try:
                saved = np.concatenate([p[f"{name}.q._coordinates"] for p in parts])
                values = {k: np.concatenate([p[f"{name}.q.{k}"] for p in parts]) for k in qs.arrays()}
            except KeyError as exc:
                raise CheckpointError(f"cannot resume from {path}: its rank files hold no quadrature state "
                                      f"{exc} of the {name}") from exc
            qrows = _match(saved, qs.coordinates(), f"{name} quadrature points", path)
            qs.restore({k: v[qrows] for k, v in values.items()})


def _loop_state(meta: dict, path: Path):
    from .simulation import LoopState

    try:
        st = dict(meta["state"])
        st["lam"] = np.array(st["lam"], dtype=float)
        st["g"] = np.array(st["g"], dtype=float)
        st["history"] = [tuple(r) for r in st["history"]]
        st["last_positive"] = tuple(st["last_positive"]) if st["last_positive"] else None
        return LoopState(**st)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"cannot read {path / 'meta.json'}: its loop state is malformed ({exc})") from exc


def load_checkpoint(sim, folder: Path) -> dict:
    """Restore the state written by save_checkpoint; refuse a different scene, mesh or rank count, and a
    missing, truncated or corrupt file (CheckpointError naming it, on every rank).

    Returns the `extra` dict saved with it (the monitors' states), on every rank. Collective.
    """
    path = folder / "checkpoint"
    comm = sim.comm
    error, meta, parts, extra, state = None, None, None, {}, None
    try:
        meta, parts, extra = _read(sim, path)
        state = _loop_state(meta, path)
    except CheckpointError as exc:
        error = exc
    agree(comm, error)  # every rank read every file: one bad file ends every rank alike, none waits
    try:
        _restore_bodies(sim, path, parts)
    except CheckpointError as exc:  # a partition whose nodes are not in the files: this rank's alone
        error = exc
    agree(comm, error)
    del parts
    sim.state = state
    restored = getattr(sim.solver, "restore_internal_force", None)
    if restored is not None:  # the Newton step's f_int^k, from the restored stress
        restored()
    try:
        sim.ledger.restore(meta["ledger"])
        sim.warnings[:] = meta["warnings"]
        sim.timers.restore(meta["timers"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        error = CheckpointError(f"cannot read {path / 'meta.json'}: its ledger, warnings or timers are "
                                f"malformed ({exc})")
    agree(comm, error)
    sim.energy_initial = sim.ledger.initial
    return extra
