"""Batch manifests: materials × shots × jobs → independent tasks, each one ``multilayer-skin …`` command.

A manifest (TOML)::

    [batch]
    name = "example"

    [[materials]]                  # presets (built-in or user), each with optional skin-flag overrides
    preset = "fitzpatrick_iii"

    [[shots]]                      # optional: scenes to render (default: the built-in comparison scene)
    scene = "shots/closeup.blend"
    object = "Head"

    [[jobs]]
    kind = "bake"                  # bake | render | reference | accuracy
    model = "transport"            # bake: --model; --blender-version as `blender_version`

    [[jobs]]
    kind = "render"
    quality = "draft"              # render: quality, resolution = [W, H], samples, seed, models

    [[jobs]]
    kind = "reference"             # the layered Monte Carlo, split into seeded chunks
    photons = 200000               # in all, per channel
    chunks = 4
    wavelengths_nm = [450, 550, 650]
    seed = 1

    [[jobs]]
    kind = "accuracy"              # one accuracy case per material (all its wavelengths and g values)
    photons = 200000

Every task writes into its own folder under the plan directory; its outputs are listed, so a finished task is
recognised and skipped (:mod:`.tasks`) and a failed one can be rerun alone.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..errors import InputError, check_table, read_toml

JOB_KEYS = {
    "bake": {"kind", "model", "blender_version", "method", "max_lobes"},
    "render": {"kind", "quality", "resolution", "samples", "seed", "models"},
    "reference": {"kind", "photons", "chunks", "wavelengths_nm", "seed", "batches", "r_mm"},
    "accuracy": {"kind", "photons"},
}
SKIN_KEYS = {"melanin", "melanin_blend", "hemoglobin", "oxygenation", "epidermis_mm", "dermis_mm", "eta",
             "anisotropy"}
#: Seeds of the chunks of one reference: base + CHUNK_SEED_STRIDE·(i + 1); the Monte Carlo offsets channels by
#: 7919 per channel, so the stride keeps every (chunk, channel) stream distinct.
CHUNK_SEED_STRIDE = 1_000_003


@dataclass
class Task:
    """One independent unit of work: ``argv`` (after ``multilayer-skin``) writes ``outputs`` (relative paths)."""

    id: str
    kind: str
    material: str
    argv: list[str]
    outputs: list[str]
    stdout: str | None = None  # relative path that receives the command's stdout (JSON), if any
    seed: int | None = None
    group: str | None = None  # chunks of one Monte Carlo reference share a group
    shot: str | None = None
    inputs: list[str] = field(default_factory=list)

    @property
    def fingerprint(self) -> str:
        """Hash of what the task runs: a finished task with another fingerprint is stale."""
        return hashlib.sha256(json.dumps([self.argv, self.outputs, self.stdout]).encode()).hexdigest()[:16]

    def to_json(self) -> dict:
        return {**asdict(self), "fingerprint": self.fingerprint}


def _int(job: dict, key: str, default: int, lo: int, hi: int, where: str) -> int:
    return _check_int(job.get(key, default), key, lo, hi, where)


def _check_int(v, key: str, lo: int, hi: int, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InputError(f"'{key}' must be an integer in {lo}–{hi}, got {v!r}", where=where)
    return v


def _floats(values, key: str, where: str) -> list[float]:
    if not isinstance(values, list) or not values or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                         for x in values):
        raise InputError(f"'{key}' must be a non-empty list of numbers, got {values!r}", where=where)
    return [float(x) for x in values]


def _csv(values) -> str:
    return ",".join(f"{x:g}" for x in values)


def _material_args(mat: dict, where: str) -> tuple[str, list[str]]:
    check_table(mat, {"preset", "name"} | SKIN_KEYS, where, required=("preset",))
    from ..skin.presets import load_library

    preset = mat["preset"]
    lib = load_library()
    if not isinstance(preset, str) or preset not in lib.presets:
        raise InputError(f"unknown preset {preset!r}; available: {', '.join(sorted(lib.presets))}", where=where)
    args = ["--preset", preset]
    for key in sorted(SKIN_KEYS & set(mat)):
        v = mat[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"'{key}' must be a number, got {v!r}", where=where)
        args += ["--" + key.replace("_", "-"), repr(float(v))]
    name = mat.get("name", preset)
    if not isinstance(name, str) or not name.replace("_", "").replace("-", "").isalnum():
        raise InputError(f"'name' must be letters, digits, '-' or '_', got {name!r}", where=where)
    return name, args


def expand(data: dict, where: str = "manifest") -> list[Task]:
    """The tasks of a parsed manifest, in a stable order (materials × shots × jobs × chunks)."""
    check_table(data, {"batch", "materials", "shots", "jobs"}, where, required=("materials", "jobs"))
    if "batch" in data:
        check_table(data["batch"], {"name", "description"}, f"{where}: [batch]")
    mats, jobs, shots = data["materials"], data["jobs"], data.get("shots", [])
    for key, val in (("materials", mats), ("jobs", jobs), ("shots", shots)):
        if not isinstance(val, list) or (key != "shots" and not val):
            raise InputError(f"'{key}' must be a list of tables ([[{key}]])", where=where)
    materials = [_material_args(m, f"{where}: materials[{i}]") for i, m in enumerate(mats)]
    names = [n for n, _ in materials]
    if len(set(names)) != len(names):
        raise InputError(f"material names must be unique, got {names}", where=where)
    shot_list: list[tuple[str, list[str], list[str]]] = []
    for i, shot in enumerate(shots):
        sw = f"{where}: shots[{i}]"
        check_table(shot, {"scene", "object", "name"}, sw, required=("scene", "object"))
        name = shot.get("name", Path(str(shot["scene"])).stem)
        shot_list.append((name, ["--scene", str(shot["scene"]), "--object", str(shot["object"])], [str(shot["scene"])]))
    tasks: list[Task] = []
    for name, margs in materials:
        for j, job in enumerate(jobs):
            jw = f"{where}: jobs[{j}]"
            if not isinstance(job, dict) or job.get("kind") not in JOB_KEYS:
                raise InputError(f"'kind' must be one of {', '.join(JOB_KEYS)}", where=jw)
            kind = job["kind"]
            check_table(job, JOB_KEYS[kind], jw)
            if kind == "bake":
                argv = ["bake", *margs, "--json"]
                for key in ("model", "blender_version", "method"):
                    if key in job:
                        argv += ["--" + key.replace("_", "-"), str(job[key])]
                if "max_lobes" in job:
                    argv += ["--max-lobes", str(_int(job, "max_lobes", 3, 1, 8, jw))]
                out = f"{name}/bake_{j}.json"
                tasks.append(Task(f"{name}.bake{j}", kind, name, argv, [out], stdout=out))
            elif kind == "render":
                for shot_name, sargs, inputs in (shot_list or [("default", [], [])]):
                    folder = f"{name}/render_{j}_{shot_name}"
                    argv = ["render", *margs, *sargs, "--out", folder, "--quality", str(job.get("quality", "draft")),
                            "--json"]
                    if "resolution" in job:
                        w, h = (_check_int(v, "resolution", 8, 8192, jw) for v in _pair(job["resolution"], jw))
                        argv += ["--resolution", str(w), str(h)]
                    if "samples" in job:
                        argv += ["--samples", str(_int(job, "samples", 32, 1, 1_000_000, jw))]
                    seed = _int(job, "seed", 0, 0, 2**31 - 2, jw)
                    argv += ["--seed", str(seed)]
                    if "models" in job:
                        argv += ["--models", ",".join(map(str, job["models"]))]
                    tasks.append(Task(f"{name}.render{j}.{shot_name}", kind, name, argv,
                                      [f"{folder}/metrics.json", f"{folder}/contact_sheet.png"],
                                      stdout=f"{folder}/stdout.json", seed=seed, shot=shot_name, inputs=inputs))
            elif kind == "reference":
                photons = _int(job, "photons", 200_000, 32, 10**12, jw)
                chunks = _int(job, "chunks", 1, 1, 100_000, jw)
                batches = _int(job, "batches", 16, 2, 1024, jw)
                if photons // chunks < batches:
                    raise InputError(f"{photons} photons in {chunks} chunks leave fewer than {batches} per chunk",
                                     where=jw)
                base = _int(job, "seed", 1, 0, 2**40, jw)
                extra = ["--wavelengths-nm", _csv(_floats(job["wavelengths_nm"], "wavelengths_nm", jw))] \
                    if "wavelengths_nm" in job else []
                if "r_mm" in job:
                    extra += ["--r-mm", _csv(_floats(job["r_mm"], "r_mm", jw))]
                per = [photons // chunks + (1 if i < photons % chunks else 0) for i in range(chunks)]
                for i in range(chunks):
                    seed = base + CHUNK_SEED_STRIDE * (i + 1)
                    out = f"{name}/reference_{j}/chunk_{i:04d}.json"
                    argv = ["reference", *margs, *extra, "--photons", str(per[i]), "--seed", str(seed), "--batches",
                            str(batches), "--json"]
                    tasks.append(Task(f"{name}.reference{j}.{i:04d}", kind, name, argv, [out], stdout=out, seed=seed,
                                      group=f"{name}.reference{j}"))
            else:  # accuracy: one task per case (wavelength × Monte Carlo anisotropy) of the README table
                from ..studies.accuracy import ACCURACY_NM

                photons = _int(job, "photons", 200_000, 32, 10**12, jw)
                if any(k in SKIN_KEYS for k in mats[names.index(name)]):
                    raise InputError("accuracy runs on presets as they are (no skin overrides)", where=jw)
                preset = margs[1]
                for g in (0.8, 0.0):
                    for lam in ACCURACY_NM:
                        case = f"{lam:g}nm_g{g:g}"
                        out = f"{name}/accuracy_{j}/{case}.json"
                        tasks.append(Task(f"{name}.accuracy{j}.{case}", kind, name,
                                          ["accuracy", "--presets", preset, "--photons", str(photons),
                                           "--wavelengths-nm", f"{lam:g}", "--g", f"{g:g}", "--json"], [out],
                                          stdout=out, group=f"{name}.accuracy{j}"))
    return tasks


def _pair(value, where: str) -> tuple:
    if not isinstance(value, list) or len(value) != 2:
        raise InputError(f"'resolution' must be [W, H], got {value!r}", where=where)
    return tuple(value)


def load_manifest(path: str | Path) -> tuple[dict, list[Task]]:
    """Read and expand a manifest file; every problem is an InputError naming the file and the field."""
    data = read_toml(path)
    return data, expand(data, where=str(Path(path)))
