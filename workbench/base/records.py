"""Typed result records and the one encoder of the package.

Every study returns a *record*: a frozen dataclass registered under a kind name, carrying a
schema version and its :class:`Provenance` (package versions, git revision, scenario content
hash, seeds).  A record saves itself as ``DIR/<name>.json`` (scalars and tables) plus, when it
holds arrays, ``DIR/<name>.npz`` (written first; the JSON file is the commit marker), both
atomically; loading gives back an equal object.  The report reads nothing else.

The API (small on purpose)::

    from workbench.base.records import Record, Provenance, record

    @record("my-study", schema=1)
    @dataclass(frozen=True)
    class MyStudy(Record):
        h: tuple[float, ...]
        table: tuple[Row, ...]          # nested dataclasses are fine
        series: np.ndarray              # arrays go to the .npz
        notes: dict[str, Any]           # free JSON-like content

    r = MyStudy(h=(0.1,), table=(), series=np.zeros(3), notes={},
                provenance=Provenance.capture(scenario=sc.to_dict(), seeds=(sc.noise.seed,)))
    r.save(out_dir)                     # out_dir/my-study.json (+ .npz); save(out_dir, "other-name")
    MyStudy.load(out_dir)               # or load_record(path), find_records(dir1, dir2, ...)
    plain(obj)                          # strict-JSON view (arrays -> lists, inf/NaN -> null) for --json

* ``provenance`` is a keyword-only field every record inherits (default: versions and git
  revision, no scenario); studies pass ``Provenance.capture(scenario=..., seeds=...)``.
* Field types drive decoding: ``tuple[X, ...]``, ``list[X]``, ``dict[str, X]``, ``X | None``,
  dataclasses, ``np.ndarray``, ``float``/``int``/``str``/``bool`` and ``Any``.  Inside ``Any`` content
  the encoder keeps every JSON value as is and tags what JSON cannot say (non-finite floats,
  tuples, dicts with non-string keys, arrays), so that round trip is exact too.  numpy scalars
  are stored as Python numbers.
* :func:`records_equal` compares two records field by field (arrays by value, dtype and shape,
  NaN equal to NaN): ``==`` of dataclasses holding arrays is ambiguous.
* A file whose schema differs from the class's is refused with a one-line
  :class:`RecordError` naming the file and both versions.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import math
import typing
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from types import NoneType, UnionType
from typing import Any, ClassVar

import numpy as np

from workbench.base.outputs import atomic_write_bytes, atomic_write_text

__all__ = ["Record", "Provenance", "RecordError", "record", "load_record", "find_records", "plain",
           "records_equal", "registered_kinds", "content_hash", "encode", "decode"]

FORMAT = "uuvwb-record"


class RecordError(ValueError):
    """A saved record that cannot be read back (unknown kind, other schema, damaged file)."""


# ------------------------------------------------------------------ provenance
def content_hash(obj: Any) -> str:
    """sha256 of the canonical (sorted-key) JSON of ``obj`` (e.g. a scenario dict)."""
    return hashlib.sha256(json.dumps(plain(obj), sort_keys=True).encode()).hexdigest()


@functools.lru_cache(maxsize=1)
def _versions_and_revision() -> tuple[tuple[tuple[str, str], ...], str]:
    from workbench.base.provenance import git_revision, versions
    return tuple(sorted(versions().items())), git_revision()


@dataclass(frozen=True)
class Provenance:
    """Where a result came from.

    versions:      package versions (workbench, casadi, numpy, python)
    git_revision:  the workbench checkout's revision ("... (with uncommitted changes)" when dirty)
    scenario_hash: sha256 of the scenario's canonical JSON (None for scenario-free studies)
    scenario_name: its name
    seeds:         the noise seeds the study ran with
    created_utc:   ISO time of the capture
    """

    versions: dict[str, str] = field(default_factory=dict)
    git_revision: str = "unknown"
    scenario_hash: str | None = None
    scenario_name: str | None = None
    seeds: tuple[int, ...] = ()
    created_utc: str = ""

    @classmethod
    def capture(cls, scenario: dict[str, Any] | None = None, seeds: tuple[int, ...] | list[int] = ()) -> "Provenance":
        """Versions and git revision of this process, and the hash of ``scenario`` (a dict)."""
        vers, rev = _versions_and_revision()
        return cls(versions=dict(vers), git_revision=rev,
                   scenario_hash=None if scenario is None else content_hash(scenario),
                   scenario_name=None if scenario is None else scenario.get("name"),
                   seeds=tuple(int(s) for s in seeds),
                   created_utc=datetime.now(timezone.utc).isoformat(timespec="seconds"))


# ------------------------------------------------------------------ registry
_REGISTRY: dict[str, type] = {}


@dataclass(frozen=True, kw_only=True)
class Record:
    """Base of every saved result (see the module docstring)."""

    KIND: ClassVar[str] = ""
    SCHEMA: ClassVar[int] = 1
    provenance: Provenance = field(default_factory=Provenance.capture)

    def save(self, directory: str | Path, name: str | None = None) -> Path:
        """Write ``directory/<name>.json`` (and ``<name>.npz`` when there are arrays); the path of the JSON."""
        return save_record(self, directory, name)

    @classmethod
    def load(cls, where: str | Path, name: str | None = None):
        """Load from a ``.json`` path, or ``where/<name or KIND>.json``; the kind must match."""
        p = Path(where)
        if p.suffix != ".json":
            p = p / f"{name or cls.KIND}.json"
        rec = load_record(p)
        if not isinstance(rec, cls):
            raise RecordError(f"{p}: holds a {type(rec).KIND!r} record, not {cls.KIND!r}")
        return rec


def record(kind: str, schema: int = 1):
    """Class decorator registering a frozen :class:`Record` dataclass under ``kind``."""
    def wrap(cls):
        if not (dataclasses.is_dataclass(cls) and issubclass(cls, Record)):
            raise TypeError(f"{cls.__name__}: a record is a dataclass deriving from Record")
        if not cls.__dataclass_params__.frozen:
            raise TypeError(f"{cls.__name__}: records are frozen dataclasses")
        if kind in _REGISTRY and _REGISTRY[kind].__qualname__ != cls.__qualname__:
            raise TypeError(f"record kind {kind!r} already registered by {_REGISTRY[kind].__qualname__}")
        cls.KIND, cls.SCHEMA = kind, int(schema)
        _REGISTRY[kind] = cls
        return cls
    return wrap


def registered_kinds() -> dict[str, type]:
    return dict(_REGISTRY)


# ------------------------------------------------------------------ the encoder
class _Arrays:
    def __init__(self, data: dict[str, np.ndarray] | None = None) -> None:
        self.data: dict[str, np.ndarray] = data if data is not None else {}

    def put(self, a: np.ndarray) -> dict[str, str]:
        if a.dtype.hasobject:
            raise TypeError("object arrays cannot be saved (use a typed numeric or string array)")
        key = f"a{len(self.data)}"
        self.data[key] = a
        return {"$array": key}

    def get(self, ref: dict[str, str]) -> np.ndarray:
        try:
            return self.data[ref["$array"]]
        except KeyError:
            raise RecordError(f"array {ref['$array']!r} missing from the record's .npz") from None


def _enc_float(x: float) -> Any:
    x = float(x)
    if math.isfinite(x):
        return x
    return {"$float": "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")}


def _encode_any(v: Any, arr: _Arrays) -> Any:
    """Untyped content: JSON values as they are; tags for what JSON cannot hold."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)) and not isinstance(v, np.bool_):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (float, np.floating)):
        return _enc_float(v)
    if isinstance(v, np.ndarray):
        return arr.put(v)
    if isinstance(v, tuple):
        return {"$tuple": [_encode_any(x, arr) for x in v]}
    if isinstance(v, list):
        return [_encode_any(x, arr) for x in v]
    if isinstance(v, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in v):
            return {k: _encode_any(x, arr) for k, x in v.items()}
        return {"$dict": [[_encode_any(k, arr), _encode_any(x, arr)] for k, x in v.items()]}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return _encode_dataclass(v, arr)
    raise TypeError(f"cannot save a value of type {type(v).__name__}")


def _decode_any(v: Any, arr: _Arrays) -> Any:
    if isinstance(v, list):
        return [_decode_any(x, arr) for x in v]
    if isinstance(v, dict):
        if len(v) == 1:
            (k, x), = v.items()
            if k == "$float":
                return float(x)
            if k == "$array":
                return arr.get(v)
            if k == "$tuple":
                return tuple(_decode_any(y, arr) for y in x)
            if k == "$dict":
                return {_decode_any(a, arr): _decode_any(b, arr) for a, b in x}
        return {k: _decode_any(x, arr) for k, x in v.items()}
    return v


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _encode_dataclass(obj: Any, arr: _Arrays) -> dict[str, Any]:
    hints = _hints(type(obj))
    return {f.name: _encode_typed(getattr(obj, f.name), hints.get(f.name, Any), arr)
            for f in dataclasses.fields(obj) if f.init}


def _encode_typed(v: Any, tp: Any, arr: _Arrays) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if v is None:
        return None
    if tp is Any or tp is object:
        return _encode_any(v, arr)
    if origin in (typing.Union, UnionType):
        inner = [a for a in args if a is not NoneType]
        return _encode_typed(v, inner[0], arr) if len(inner) == 1 else _encode_any(v, arr)
    if tp is np.ndarray or origin is np.ndarray:
        return arr.put(np.asarray(v))
    if dataclasses.is_dataclass(tp):
        return _encode_dataclass(v, arr)
    if origin in (tuple, list):
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return [_encode_typed(x, args[0], arr) for x in v]
        if origin is tuple and args:
            return [_encode_typed(x, a, arr) for x, a in zip(v, args)]
        return [_encode_typed(x, args[0] if args else Any, arr) for x in v]
    if origin is dict:
        kt, vt = args if args else (Any, Any)
        if kt is str and all(isinstance(k, str) and not k.startswith("$") for k in v):
            return {k: _encode_typed(x, vt, arr) for k, x in v.items()}
        return {"$dict": [[_encode_any(k, arr), _encode_typed(x, vt, arr)] for k, x in v.items()]}
    if tp is float:
        return _enc_float(v)
    if tp in (int, str, bool):
        return tp(v)
    return _encode_any(v, arr)


def _decode_typed(v: Any, tp: Any, arr: _Arrays) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if v is None:
        return None
    if tp is Any or tp is object:
        return _decode_any(v, arr)
    if origin in (typing.Union, UnionType):
        inner = [a for a in args if a is not NoneType]
        return _decode_typed(v, inner[0], arr) if len(inner) == 1 else _decode_any(v, arr)
    if tp is np.ndarray or origin is np.ndarray:
        return arr.get(v)
    if dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        kw = {f.name: _decode_typed(v[f.name], hints.get(f.name, Any), arr)
              for f in dataclasses.fields(tp) if f.init and f.name in v}
        return tp(**kw)
    if origin in (tuple, list):
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode_typed(x, args[0], arr) for x in v)
        if origin is tuple and args:
            return tuple(_decode_typed(x, a, arr) for x, a in zip(v, args))
        seq = [_decode_typed(x, args[0] if args else Any, arr) for x in v]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        vt = args[1] if args else Any
        if isinstance(v, dict) and list(v) == ["$dict"]:
            return {_decode_any(a, arr): _decode_typed(b, vt, arr) for a, b in v["$dict"]}
        return {k: _decode_typed(x, vt, arr) for k, x in v.items()}
    if tp is float:
        return float(v["$float"]) if isinstance(v, dict) else float(v)
    return _decode_any(v, arr)


def encode(obj: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """(JSON tree, arrays) of a dataclass or untyped value."""
    arr = _Arrays()
    tree = _encode_dataclass(obj, arr) if dataclasses.is_dataclass(obj) else _encode_any(obj, arr)
    return tree, arr.data


def decode(tree: Any, arrays: dict[str, np.ndarray], tp: Any = Any) -> Any:
    """Inverse of :func:`encode` for a value of type ``tp``."""
    return _decode_typed(tree, tp, _Arrays(dict(arrays)))


# ------------------------------------------------------------------ files
def save_record(rec: Record, directory: str | Path, name: str | None = None) -> Path:
    if not isinstance(rec, Record) or not rec.KIND:
        raise TypeError(f"{type(rec).__name__} is not a registered record")
    name = name or rec.KIND
    d = Path(directory)
    tree, arrays = encode(rec)
    npz = d / f"{name}.npz"
    doc = {"format": FORMAT, "record": rec.KIND, "schema": rec.SCHEMA, "name": name,
           "arrays": f"{name}.npz" if arrays else None, "data": tree}
    if arrays:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(npz, buf.getvalue())
    path = d / f"{name}.json"
    atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return path


def _read_doc(path: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == FORMAT else None


def load_record(path: str | Path) -> Record:
    """The record saved at ``path`` (a ``.json`` written by :meth:`Record.save`)."""
    path = Path(path)
    doc = _read_doc(path)
    if doc is None:
        raise RecordError(f"{path}: not a saved workbench record")
    cls = _REGISTRY.get(doc["record"])
    if cls is None:
        raise RecordError(f"{path}: unknown record kind {doc['record']!r} (known: {', '.join(sorted(_REGISTRY))})")
    if int(doc["schema"]) != cls.SCHEMA:
        raise RecordError(f"{path}: {doc['record']!r} schema {doc['schema']} on disk, this workbench reads "
                          f"schema {cls.SCHEMA}; re-run the study")
    arrays: dict[str, np.ndarray] = {}
    if doc.get("arrays"):
        npz = path.parent / doc["arrays"]
        try:
            with np.load(npz, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except OSError as exc:
            raise RecordError(f"{path}: its arrays {npz.name} cannot be read ({exc})") from None
    return decode(doc["data"], arrays, cls)


def find_records(*dirs: str | Path) -> list[tuple[Path, Record]]:
    """Every record saved directly in each folder or in its ``data/`` subfolder, in order, with
    its path.  Files that are not records are skipped; a damaged record raises RecordError."""
    out = []
    for d in dirs:
        d = Path(d)
        for folder in (d, d / "data"):
            if not folder.is_dir():
                continue
            for p in sorted(folder.glob("*.json")):
                if p.name.startswith(".") or _read_doc(p) is None:
                    continue
                out.append((p, load_record(p)))
    return out


# ------------------------------------------------------------------ views
def plain(obj: Any) -> Any:
    """Strict-JSON view of results for printing: dataclasses -> dicts, arrays -> lists, numpy
    scalars -> numbers, non-finite floats -> None (JSON has no inf/NaN)."""
    t = type(obj)
    if t is str or t is int or t is bool or obj is None:   # the common leaves first (a sweep's
        return obj                                         # records are mostly these)
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is dict:
        return {k if type(k) is str else str(k): plain(v) for k, v in obj.items()}
    if t is list:
        return [plain(v) for v in obj]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    return obj


def records_equal(a: Any, b: Any) -> bool:
    """Deep equality with arrays compared by dtype, shape and value (NaN == NaN) and floats
    with NaN == NaN; types must match exactly (a tuple is not a list)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and bool(
            np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    if dataclasses.is_dataclass(a):
        return all(records_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return list(a) == list(b) and all(records_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(records_equal(x, y) for x, y in zip(a, b))
    return a == b
