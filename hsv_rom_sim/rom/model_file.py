"""The trained-model file: one ``.npz`` with a JSON header, arrays and a sha256 checksum.

Members (``allow_pickle=False``): ``header`` (UTF-8 JSON as uint8), ``coef`` (q, n_active),
``terms`` (n_active,) indices into the complete basis, ``exponents`` (n_active, d) of those
terms (checked against the basis on load), ``box_lo``/``box_hi`` (SI), ``output_scale`` (q,),
``x0``/``u0``/``f0`` (reference of the 2step_exact form), optional ``trim_x0``/``trim_u0``, and
``sha256``: the digest of the header bytes and of every array (name, dtype, shape, bytes) in
name order.

The header holds the format name and version, package version, plant id, spec and hash, the
training-config hash and the config itself, variable names and units, polynomial inputs (and
the dropped ones with their measured influence), form, basis, order, r, compression tolerance
and scale, test metrics, sample counts, seed, timings and the training history.

:func:`save_model` writes atomically (temporary file in the same directory, fsync, os.replace).
:func:`load_model` validates everything and raises :class:`ModelFileError` naming the path and
the reason: unreadable or truncated file, checksum mismatch (tampered), another format version,
another package version (major.minor), or another plant than ``expect_plant``.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..plants.base import DERIVED_RTOL, Plant, SampleBox, check_plant_target, values_close
from ..util.fsio import atomic_write
from ..util.hashing import config_hash
from ..util.npz import savez
from ..util.version import package_version
from .svd_rom import RomModel

ENVELOPE_FORMAT = "hsv_rom_sim.envelope_rom"

__all__ = ["FORMAT", "FORMAT_VERSION", "ModelFileError", "save_model", "load_model",
           "read_header", "default_model_path", "envelope_model_path", "paper_model_path",
           "shipped_model_path", "package_version", "DEFAULT_MODEL_NAME", "ENVELOPE_MODEL_NAME",
           "PAPER_MODEL_NAME", "SHIPPED_MODELS"]

FORMAT = "hsv_rom_sim.svd_rom"
FORMAT_VERSION = 1
#: The shipped envelope-form model (issue 18; rom/envelope/): config/train_ic3x_envelope.yaml;
#: the whole flight envelope of config/ic3x_envelope.yaml, all axes. The default.
ENVELOPE_MODEL_NAME = "ic3x_envelope.npz"
#: The shipped paper-form model (Klock & Cesnik's Table 3 box about trim): config/train_ic3x.yaml;
#: docs/paper-reproduction.md and benchmarks/paper.py use it.
PAPER_MODEL_NAME = "ic3x_paper.npz"
DEFAULT_MODEL_NAME = ENVELOPE_MODEL_NAME
#: Names a user may give instead of a path (sim_node's model_path, campaigns' model).
SHIPPED_MODELS = {"default": DEFAULT_MODEL_NAME, "envelope": ENVELOPE_MODEL_NAME, "paper": PAPER_MODEL_NAME}
_REQUIRED = ("header", "coef", "terms", "exponents", "box_lo", "box_hi", "output_scale",
             "x0", "u0", "f0", "sha256")


class ModelFileError(ValueError):
    """A model file that cannot be used: the message names the path and the reason."""


def default_model_path() -> Path:
    """Path of the default shipped IC3X model (the envelope model) inside the package (hsv_rom_sim/models/)."""
    return Path(__file__).resolve().parent.parent / "models" / DEFAULT_MODEL_NAME


def envelope_model_path() -> Path:
    """Path of the shipped IC3X envelope model (rom/envelope/, the whole flight envelope of
    config/ic3x_envelope.yaml) inside the package (hsv_rom_sim/models/)."""
    return Path(__file__).resolve().parent.parent / "models" / ENVELOPE_MODEL_NAME


def paper_model_path() -> Path:
    """Path of the shipped IC3X paper-form model (the paper's Table 3 box about trim)."""
    return Path(__file__).resolve().parent.parent / "models" / PAPER_MODEL_NAME


def shipped_model_path(name_or_path: str | os.PathLike | None) -> Path:
    """``default`` / ``envelope`` / ``paper`` (or None, '') -> the shipped model's path; anything
    else is a path, returned as given."""
    if name_or_path is None or str(name_or_path) in ("", "default"):
        return default_model_path()
    if str(name_or_path) in SHIPPED_MODELS:
        return Path(__file__).resolve().parent.parent / "models" / SHIPPED_MODELS[str(name_or_path)]
    return Path(name_or_path)


def _digest(header: bytes, arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(b"header\0")
    h.update(header)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


def _save_envelope(model: Any, path: Path) -> Path:
    header = {**model.header_fields(), "package_version": package_version(),
              "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
    hbytes = json.dumps(_jsonable(header), sort_keys=True, indent=1).encode()
    arrays = model.arrays()
    digest = _digest(hbytes, arrays)
    arrays["header"] = np.frombuffer(hbytes, dtype=np.uint8)
    arrays["sha256"] = np.frombuffer(digest.encode(), dtype=np.uint8)
    atomic_write(path, lambda fh: savez(fh, arrays))
    return path


def save_model(model: Any, path: str | os.PathLike) -> Path:
    """Write ``model`` (a RomModel or an envelope model) to ``path`` atomically; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if getattr(model, "form", None) == "envelope":
        return _save_envelope(model, path)
    header = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "package_version": package_version(),
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "plant_id": model.plant_id, "plant_spec": model.plant_spec,
        "plant_hash": model.info.get("plant_hash"), "config_hash": model.info.get("config_hash"),
        "plant_derived": model.info.get("plant_derived", {}),
        "state_names": list(model.state_names), "state_units": list(model.state_units),
        "input_names": list(model.input_names), "input_units": list(model.input_units),
        "modal_state_names": list(model.modal_state_names), "box_units": list(model.box.units),
        "poly_inputs": list(model.poly_inputs), "form": model.form, "basis": model.basis_kind,
        "order": model.order, "rank": model.rank, "compression_tol": model.compression_tol,
        "n_active_terms": model.n_active_terms, "n_terms_full": model.basis.n_terms,
        "has_trim": model.trim is not None, "metrics": model.metrics, "info": model.info,
    }
    hbytes = json.dumps(_jsonable(header), sort_keys=True, indent=1).encode()
    arrays: dict[str, np.ndarray] = {
        "header": np.frombuffer(hbytes, dtype=np.uint8),
        "coef": model.coef, "terms": model.terms.astype(np.int64),
        "exponents": model.basis.exponents[model.terms].astype(np.int16),
        "box_lo": model.box.lo, "box_hi": model.box.hi, "output_scale": model.output_scale,
        "x0": model.x0, "u0": model.u0, "f0": model.f0,
    }
    if model.trim is not None:
        arrays["trim_x0"], arrays["trim_u0"] = model.trim
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    digest = _digest(hbytes, {k: v for k, v in arrays.items() if k != "header"})
    arrays["sha256"] = np.frombuffer(digest.encode(), dtype=np.uint8)
    atomic_write(path, lambda fh: savez(fh, arrays))
    return path


def _read(path: Path, required: tuple[str, ...] = ("header", "sha256")
          ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not path.exists():
        raise ModelFileError(f"{path}: no such model file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise ModelFileError(f"{path}: not a readable model file (truncated or not an .npz): "
                             f"{type(exc).__name__}: {exc}") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ModelFileError(f"{path}: not an hsv_rom_sim model file (missing {missing})")
    hbytes = arrays["header"].tobytes()
    stored = arrays["sha256"].tobytes().decode("ascii", "replace")
    actual = _digest(hbytes, {k: v for k, v in arrays.items() if k not in ("header", "sha256")})
    if stored != actual:
        raise ModelFileError(f"{path}: checksum mismatch (file modified or corrupted): stored "
                             f"{stored[:16]}..., computed {actual[:16]}...")
    try:
        header = json.loads(hbytes.decode())
    except (UnicodeDecodeError, ValueError) as exc:
        raise ModelFileError(f"{path}: header is not valid JSON: {exc}") from None
    return header, arrays


def read_header(path: str | os.PathLike) -> dict[str, Any]:
    """The validated JSON header of a model file (checksum checked)."""
    return _read(Path(path))[0]


def _major_minor(v: str) -> tuple[str, ...]:
    return tuple(v.split("+")[0].split(".")[:2])


def _check_plant(path: Path, header: Mapping[str, Any],
                 expect: Plant | Mapping[str, Any] | str) -> None:
    """Refuse a model trained for another plant: the plant id, the hash of the plant's *declared*
    spec (exact), and for a Plant instance the numbers it computes (trim thrust, ...) within
    :data:`DERIVED_RTOL` of the stored ones (another CPU changes their last bits, nothing more)."""
    want_id: str | None
    want_hash: str | None
    if isinstance(expect, str):
        want_id, want_hash = expect, None
    else:
        spec = expect.spec() if isinstance(expect, Plant) else dict(expect)
        want_hash = config_hash(spec)
        want_id = expect.plant_id if isinstance(expect, Plant) else None
    if want_id is not None and header.get("plant_id") != want_id:
        raise ModelFileError(f"{path}: model is for plant {header.get('plant_id')!r}, not {want_id!r}")
    if want_hash is not None and header.get("plant_hash") != want_hash:
        raise ModelFileError(f"{path}: model is for another configuration of plant "
                             f"{header.get('plant_id')!r} (declared-spec hash "
                             f"{str(header.get('plant_hash'))[:12]}, expected {want_hash[:12]}; "
                             f"model spec {header.get('plant_spec')}); retrain it with train_node")
    if isinstance(expect, Plant):
        diff = values_close(header.get("plant_derived") or {}, expect.derived(), DERIVED_RTOL)
        if diff:
            raise ModelFileError(f"{path}: plant {header.get('plant_id')!r} has the declared "
                                 f"configuration of the model but computes other numbers than the "
                                 f"plant that trained it ({diff}): the plant code changed; retrain "
                                 f"it with train_node")


def _check_plant_spec(path: Path, spec: Any, plant_modules: Iterable[str]) -> None:
    """The header's plant spec is well formed and names a plant that may be imported (built in or
    trusted at run time); nothing is imported here."""
    if not isinstance(spec, Mapping) or not isinstance(spec.get("class"), str) or \
            not isinstance(spec.get("args", {}), Mapping):
        raise ModelFileError(f"{path}: plant_spec must be {{'class': 'module:Class', 'args': {{...}}}}, "
                             f"got {spec!r}")
    try:
        check_plant_target(spec["class"], plant_modules)
    except ValueError as exc:
        raise ModelFileError(f"{path}: refused: the model file names its plant {spec['class']!r}; "
                             f"{exc}") from None


_ENVELOPE_REQUIRED = ("center", "half_width", "box_lo", "box_hi", "trim_x0", "trim_u0")


def _check_version(path: Path, header: Mapping[str, Any], version: int, check_version: bool) -> None:
    fv = header.get("format_version")
    if fv != version:
        raise ModelFileError(f"{path}: model file format version {fv}, this hsv_rom_sim reads version "
                             f"{version}; retrain it with train_node")
    pv, mine = str(header.get("package_version", "unknown")), package_version()
    if check_version and "unknown" not in (pv, mine) and _major_minor(pv) != _major_minor(mine):
        raise ModelFileError(f"{path}: written by hsv_rom_sim {pv}, this is {mine}; retrain it with "
                             f"train_node (or load with check_version=False)")


def _load_envelope(path: Path, header: dict[str, Any], arrays: dict[str, np.ndarray],
                   expect_plant: Any, check_version: bool, plant_modules: Iterable[str],
                   compiled: bool | str | None) -> Any:
    """An envelope-form model (rom/envelope/model.py), validated like the paper form's."""
    from .envelope.model import FORMAT_VERSION as ENV_VERSION, EnvelopeModel
    missing = [k for k in _ENVELOPE_REQUIRED if k not in arrays]
    if missing:
        raise ModelFileError(f"{path}: not an hsv_rom_sim envelope model file (missing {missing})")
    _check_version(path, header, ENV_VERSION, check_version)
    _check_plant_spec(path, header.get("plant_spec"), plant_modules)
    if expect_plant is not None:
        _check_plant(path, header, expect_plant)
    try:
        model = EnvelopeModel.from_file_parts(header, arrays, compiled=compiled)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: inconsistent model file: {type(exc).__name__}: {exc}") from None
    model.path = path
    model.header = header
    return model


def load_model(path: str | os.PathLike | None = None, *,
               expect_plant: Plant | Mapping[str, Any] | str | None = None,
               check_version: bool = True, plant_modules: Iterable[str] = (),
               compiled: bool | str | None = None) -> Any:
    """Load and validate a model file (the paper form's :class:`RomModel` or an envelope-form
    ``EnvelopeModel``, by the header's format) (default: :func:`default_model_path`).

    ``compiled``: build the compiled rate (numba; None = when available, False = the numpy path
    only, e.g. a process that evaluates a few points and never steps; ``"aot"`` = through this
    host's ahead-of-time build when there is one (util/aot.py: numba is not loaded), else as None).

    ``expect_plant`` (a Plant, a plant spec mapping, or a plant id) refuses a model trained for
    another plant or plant configuration (see :func:`_check_plant`: declared identity exact,
    computed numbers within round-off). A file whose plant spec names a module that is neither
    built in nor in ``plant_modules`` (or ``HSV_ROM_SIM_PLANT_MODULES``) is refused: nothing a
    model file names is imported on its say-so (README, "Trust model"). ``check_version`` refuses a
    model written by another
    package major.minor version.
    """
    path = Path(path) if path is not None else default_model_path()
    header, arrays = _read(path)
    if header.get("format") == ENVELOPE_FORMAT:
        return _load_envelope(path, header, arrays, expect_plant, check_version, plant_modules,
                              compiled)
    missing = [k for k in _REQUIRED if k not in arrays]
    if missing:
        raise ModelFileError(f"{path}: not an hsv_rom_sim model file (missing {missing})")
    if header.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not an hsv_rom_sim SVD ROM file (format {header.get('format')!r})")
    _check_version(path, header, FORMAT_VERSION, check_version)
    _check_plant_spec(path, header.get("plant_spec"), plant_modules)
    if expect_plant is not None:
        _check_plant(path, header, expect_plant)
    try:
        names = tuple(header["state_names"]) + tuple(header["input_names"])
        box = SampleBox(names, arrays["box_lo"], arrays["box_hi"], tuple(header["box_units"]))
        trim = (arrays["trim_x0"], arrays["trim_u0"]) if header.get("has_trim") else None
        model = RomModel(
            plant_id=header["plant_id"], plant_spec=header["plant_spec"],
            state_names=header["state_names"], state_units=header["state_units"],
            input_names=header["input_names"], input_units=header["input_units"],
            modal_state_names=header["modal_state_names"], box=box, form=header["form"],
            basis_kind=header["basis"], order=int(header["order"]),
            poly_inputs=header["poly_inputs"], terms=arrays["terms"], coef=arrays["coef"],
            rank=header.get("rank"), compression_tol=float(header["compression_tol"]),
            output_scale=arrays["output_scale"],
            reference=(arrays["x0"], arrays["u0"], arrays["f0"]), trim=trim,
            metrics=header.get("metrics", {}), info=header.get("info", {}), compiled=compiled)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: inconsistent model file: {type(exc).__name__}: {exc}") from None
    if model.terms.size and (model.terms.min() < 0 or model.terms.max() >= model.basis.n_terms):
        raise ModelFileError(f"{path}: term indices outside the basis of {model.basis.n_terms} terms")
    if not np.array_equal(model.basis.exponents[model.terms], arrays["exponents"]):
        raise ModelFileError(f"{path}: term exponents do not match this package's basis ordering; "
                             f"retrain it with train_node")
    if not np.all(np.isfinite(model.coef)):
        raise ModelFileError(f"{path}: coefficients are not all finite")
    model.path = path
    model.header = header
    return model
