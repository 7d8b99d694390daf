"""Compares this package with the contract the Rust build describes (`encircle contract --json`)."""

import ctypes
import re

from . import domain as d
from . import payloads as p

_SCALARS = {ctypes.c_double: "f64", ctypes.c_uint64: "u64", ctypes.c_uint32: "u32", ctypes.c_int32: "i32"}
_FLAGS = {"uav": p.flags, "run": p.run_flags, "setpoint": p.setpoint_flags, "control": p.control,
          "fault_source": p.fault_source}
# Keys of a contract's service that describe it to a reader and are no creation parameter.
_DESCRIPTIVE = {"name", "pattern", "event_ids", "count"}
_ENUMS = {"SetpointKind": p.SetpointKind, "SolveStatus": p.SolveStatus, "FaultKind": p.FaultKind,
          "LifecycleKind": p.LifecycleKind}


def field_layout(cls) -> list:
    """[{name, offset, size, type, count}] of a ctypes structure."""
    out = []
    for name, ctype in cls._fields_:
        elem, count = (ctype._type_, ctype._length_) if issubclass(ctype, ctypes.Array) else (ctype, 1)
        out.append({"name": name, "offset": getattr(cls, name).offset, "size": ctypes.sizeof(ctype),
                    "type": _SCALARS.get(elem, elem.__name__), "count": count})
    return out


def _norm_type(t) -> str:
    """`[f64; 2]` → `f64`, `encircle::msg::TargetState::v1` → `TargetState`."""
    t = str(t).strip()
    m = re.fullmatch(r"\[\s*(.+?)\s*;\s*\d+\s*\]", t)
    t = m.group(1) if m else t
    parts = [x for x in t.split("::") if not re.fullmatch(r"v\d+", x)]
    return parts[-1] if parts else t


def _pairs(values) -> dict:
    """A contract's {name: value}, also from a list of {"name", "value"}."""
    if isinstance(values, list):
        return {v.get("name"): v.get("value") for v in values if isinstance(v, dict)}
    return dict(values)


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _check_payload(want: dict, diffs: list) -> None:
    name = want.get("name")
    cls = next((c for c in p.PAYLOADS if c.__name__ == name), None)
    if cls is None:
        diffs.append(f"payload {name}: not in the package")
        return
    for k, have in (("type_name", cls.type_name()), ("size", ctypes.sizeof(cls)), ("align", ctypes.alignment(cls))):
        if k in want and want[k] != have:
            diffs.append(f"payload {name}: {k} is {want[k]!r} in the contract, {have!r} here")
    ours = {f["name"]: f for f in field_layout(cls)}
    theirs = {f["name"]: f for f in want.get("fields", [])}
    for fname in sorted(set(ours) ^ set(theirs)):
        where = "the contract" if fname in theirs else "the package"
        diffs.append(f"payload {name}: field {fname} only in {where}")
    for fname in sorted(set(ours) & set(theirs)):
        for k in ("offset", "size", "type", "count"):
            want_v, have_v = theirs[fname].get(k), ours[fname][k]
            if k == "type" and want_v is not None:
                want_v, have_v = _norm_type(want_v), _norm_type(have_v)
            if k in theirs[fname] and want_v != have_v:
                diffs.append(f"payload {name}.{fname}: {k} is {theirs[fname][k]!r} in the contract, "
                             f"{ours[fname][k]!r} here")


def _our_service(params: d.ServiceParams, name: str, pattern: str):
    """Ours of a contract's service: `setpoint/<i>` (any index spelling) is `setpoint/0`."""
    name = re.sub(r"^encircle/[^/]+/", "", name)
    name = re.sub(r"/(<[^>]*>|\{[^}]*\}|\d+)$", "/0", name)
    is_event = pattern == "event"
    return next((s for s in params.all(1) if s.name == name and (s.pattern == "event") == is_event), None)


_UNKNOWN = object()


def _header_type(header) -> dict:
    """A user header as the contract lists it: iceoryx2's `()` for none."""
    if header is None:
        return {"type_name": "()", "size": 0, "align": 1}
    return {"type_name": header.type_name(), "size": ctypes.sizeof(header), "align": ctypes.alignment(header)}


def _check_service(want: dict, params: d.ServiceParams, diffs: list) -> None:
    name, pattern = want.get("name", "?"), want.get("pattern", "")
    ours = _our_service(params, name, pattern)
    if ours is None:
        diffs.append(f"service {name} ({pattern}): not in the package")
        return
    for k, v in want.items():
        if k in _DESCRIPTIVE:
            continue
        have = getattr(ours, k, _UNKNOWN)
        header = getattr(ours, "user_header", None)
        if k == "payload":
            have = v if v in (ours.payload.__name__, ours.payload.type_name()) else ours.payload.__name__
        elif k == "type_name":
            have = ours.payload.type_name()
        elif k == "user_header":
            have = _header_type(header)
        elif k == "user_header_payload":
            have = None if header is None else header.__name__
        if have is _UNKNOWN:
            diffs.append(f"service {name}: {k} is not known here")
        elif have != v:
            diffs.append(f"service {name}: {k} is {v!r} in the contract, {have!r} here")


def _check_values(what: str, theirs: dict, ours: dict, diffs: list) -> None:
    norm = {_key(k): v for k, v in ours.items()}
    for k, v in _pairs(theirs).items():
        if _key(k) not in norm:
            diffs.append(f"{what} {k}: not in the package")
        elif norm[_key(k)] != v:
            diffs.append(f"{what} {k}: {v!r} in the contract, {norm[_key(k)]!r} here")


def _public(ns) -> dict:
    return {k: v for k, v in vars(ns).items() if k.isupper()}


def check_contract(contract: dict, n: int | None = None, lockstep: bool | None = None) -> list:
    """The differences between this package and `contract` (the JSON of `encircle contract
    --json`, parsed), as sentences; empty when they agree. Services are compared for a swarm of
    `n` in the given mode (by default the contract's own `n` and `lockstep`, else 3 and lockstep).
    """
    diffs: list = []
    for want in contract.get("payloads", []):
        _check_payload(want, diffs)
    shape = contract.get("shape", {})
    n = shape.get("n", 3) if n is None else n
    lockstep = shape.get("lockstep", True) if lockstep is None else lockstep
    params = d.ServiceParams(n, lockstep, bool(shape.get("bridged", False)), int(shape.get("batch", 1)))
    for want in contract.get("services", []):
        _check_service(want, params, diffs)
    consts = {k: v for k, v in vars(p).items() if k.isupper() and isinstance(v, (int, float))}
    consts.update({k: v for k, v in vars(d).items() if k.isupper() and isinstance(v, (int, str))})
    _check_values("constant", contract.get("constants", {}), consts, diffs)
    for group, values in contract.get("flags", {}).items():
        ns = _FLAGS.get(group)
        if ns is None:
            diffs.append(f"flags {group}: not in the package")
        else:
            _check_values(f"flag {group}", values, _public(ns), diffs)
    for ename, values in contract.get("enums", {}).items():
        enum = _ENUMS.get(ename)
        if enum is None:
            diffs.append(f"enum {ename}: not in the package")
        else:
            _check_values(f"enum {ename}", values, {m.name: int(m) for m in enum}, diffs)
    return diffs
