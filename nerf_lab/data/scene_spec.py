"""Validation of scene specs for the built-in simulator (see :mod:`nerf_lab.data.simulator`).

A *spec* is a plain mapping (a Hydra node under ``conf/scene/``, a dict, or a ``DictConfig``).
:func:`resolve_spec` checks every key and value, fills defaults and returns a canonical, JSON-serialisable
dict: two specs that mean the same scene resolve to the same dict (effects are put in canonical order,
``fov_deg`` becomes ``camera_angle_x``, scalars become lists, ...), so its hash identifies the scene.

Errors are :class:`SceneSpecError` (a ``ValueError``) whose message starts with the offending key path,
e.g. ``objects[2].material.shininess: must be >= 0`` or ``unknown key 'colour' in objects[0].material``.

Spec reference (defaults in brackets)::

    name: str                      ["scene"]  letters, digits, '_', '-', '.'
    description: str               [""]
    seed: int                      [0]
    effects: [lambert, specular, shadows, translucency, antialiasing, noise, volume]   [[lambert]]
    ambient: float | [r,g,b]       [0.3]       (used by `lambert`)
    background: [r,g,b] | transparent   [[1,1,1]]
    objects:                       (at least one)
      - type: sphere | box | cylinder | plane
        name: str                  ["<type><index>"]
        position: [x,y,z]          [[0,0,0]]   (these four may also sit in a nested `transform:` block)
        rotation: [rx,ry,rz]       [[0,0,0]]  degrees, extrinsic x then y then z (R = Rz Ry Rx)
        radius: float              sphere, cylinder [0.5]
        height: float              cylinder (along its local z, centred on `position`) [1.0]
        size: [x,y,z] | [x,y]      box (full edge lengths) [[1,1,1]]; plane (local xy, normal +z) [[4,4]]
        material:
          albedo: [r,g,b] in [0,1]     [[0.8,0.8,0.8]]
          specular: float >= 0         [0]     (> 0 needs effect `specular`)
          shininess: float >= 0        [32]
          opacity: float in [0,1]      [1]     (< 1 needs effect `translucency`)
          emission: [r,g,b] >= 0       [[0,0,0]]
    lights:                        [[{type: directional, direction: [0.5, 0.3, 0.8], intensity: 0.7}]]
      - type: directional | point
        direction: [x,y,z]         directional: points FROM the scene TOWARD the light (sun position)
        position: [x,y,z]          point (irradiance = intensity * color / distance^2)
        color: [r,g,b] >= 0        [[1,1,1]]
        intensity: float >= 0      [1]
    cameras:
      views: {train, val, test}    [{train: 100, val: 4, test: 20}]
      radius: float > 0            [4.0]   orbit radius about `target`
      elevation_deg: [lo, hi] | x  [[15, 60]]
      azimuth_deg: [lo, hi]        [the whole circle]   an arc: the cameras spread evenly over it, facing
                                   one way (a forward-facing capture, as LLFF's: format=llff)
      camera_angle_x: radians      [0.6911112070083618]   (or fov_deg: degrees, not both)
      resolution: [H, W] | int     [[64, 64]]
      target: [x,y,z]              [[0,0,0]]
    media:                         [[]]  (non-empty needs effect `volume`)
      - {type: fog, density, color, bounds: {min: [..], max: [..]}}   or  sphere: {center, radius}
            (neither: the objects' bounding sphere about the camera target)
      - {type: gaussian, center, sigma, density (peak), color}
      - {type: slab, center, axis: x|y|z, thickness, extent: [a, b] (sizes along the other two axes,
            in x,y,z order) [[2,2]], density, color}
    noise: {std}                   [{std: 0.02}]   only with effect `noise`
    antialiasing: {samples}        [{samples: 4}]  perfect square; only with effect `antialiasing`
    volume: {steps}                [{steps: 64}]   closed-form intervals per ray; only with `volume`

In the resolved spec the blocks ``noise`` / ``antialiasing`` / ``volume`` are ``None`` when their effect is
not listed.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from nerf_lab.errors import UserInputError

EFFECTS: tuple[str, ...] = ("lambert", "specular", "shadows", "translucency", "antialiasing", "noise", "volume")
BLENDER_CAMERA_ANGLE_X = 0.6911112070083618
OBJECT_TYPES = ("sphere", "box", "cylinder", "plane")
LIGHT_TYPES = ("directional", "point")
MEDIUM_TYPES = ("fog", "gaussian", "slab")
GAUSSIAN_EXTENT_SIGMAS = 3.0  # a Gaussian blob counts as a ball of this many sigmas for bounds

_TOP_KEYS = (
    "name", "description", "seed", "effects", "ambient", "background", "objects", "lights", "cameras",
    "media", "noise", "antialiasing", "volume",
)
_MATERIAL_KEYS = ("albedo", "specular", "shininess", "opacity", "emission")
_OBJECT_COMMON = ("type", "name", "position", "rotation", "material")
_OBJECT_SHAPE_KEYS = {
    "sphere": ("radius",),
    "box": ("size",),
    "cylinder": ("radius", "height"),
    "plane": ("size",),
}
_CAMERA_KEYS = ("views", "radius", "elevation_deg", "azimuth_deg", "camera_angle_x", "fov_deg", "resolution", "target")
_MEDIUM_KEYS = {
    "fog": ("type", "density", "color", "bounds", "sphere"),
    "gaussian": ("type", "center", "sigma", "density", "color"),
    "slab": ("type", "center", "axis", "thickness", "extent", "density", "color"),
}
_DEFAULT_LIGHTS = [{"type": "directional", "direction": [0.5, 0.3, 0.8], "intensity": 0.7}]


class SceneSpecError(UserInputError):
    """An invalid scene spec; the message starts with the offending key path."""


# ----------------------------------------------------------------------------------------------- helpers
def _err(path: str, msg: str) -> SceneSpecError:
    return SceneSpecError(f"{path}: {msg}" if path else msg)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _plain(obj: Any) -> Any:
    """DictConfig / ListConfig -> plain containers (resolving interpolations); other values unchanged."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover
        return copy.deepcopy(obj)
    if isinstance(obj, (DictConfig, ListConfig)):
        return OmegaConf.to_container(obj, resolve=True)
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _mapping(value: Any, path: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise _err(path, f"must be a mapping, got {type(value).__name__}")
    return dict(value)


def _check_keys(m: Mapping, allowed: Sequence[str], path: str, what: str | None = None) -> None:
    for k in m:
        if not isinstance(k, str) or k not in allowed:
            where = path if path else "scene spec"
            extra = f" ({what} takes: {', '.join(allowed)})" if what else f" (allowed: {', '.join(allowed)})"
            raise SceneSpecError(f"unknown key {k!r} in {where}{extra}")


def _number(value: Any, path: str, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(path, f"must be a {'whole number' if integer else 'number'}, got {value!r}")
    if integer and (isinstance(value, float) and not value.is_integer()):
        raise _err(path, f"must be a whole number, got {value!r}")
    if not math.isfinite(value):
        raise _err(path, f"must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise _err(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and (value >= hi if hi_open else value > hi):
        raise _err(path, f"must be {'<' if hi_open else '<='} {hi:g}, got {value!r}")
    return int(value) if integer else float(value)


def _vector(value: Any, path: str, n: int = 3, **bounds: Any) -> list[float]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != n:
        raise _err(path, f"must be a list of {n} numbers, got {value!r}")
    return [_number(v, f"{path}[{i}]", **bounds) for i, v in enumerate(value)]


def _color(value: Any, path: str, hi: float | None = None) -> list[float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 3
    return _vector(value, path, 3, lo=0.0, hi=hi)


def _nonzero(vec: list[float], path: str) -> list[float]:
    if math.sqrt(sum(v * v for v in vec)) < 1e-12:
        raise _err(path, "must be a non-zero vector")
    return vec


# ------------------------------------------------------------------------------------------ sub-specs
def _resolve_material(raw: Any, path: str) -> dict:
    m = _mapping(raw, path)
    _check_keys(m, _MATERIAL_KEYS, path)
    return {
        "albedo": _color(m.get("albedo", [0.8, 0.8, 0.8]), _join(path, "albedo"), hi=1.0),
        "specular": _number(m.get("specular", 0.0), _join(path, "specular"), lo=0.0),
        "shininess": _number(m.get("shininess", 32.0), _join(path, "shininess"), lo=0.0),
        "opacity": _number(m.get("opacity", 1.0), _join(path, "opacity"), lo=0.0, hi=1.0),
        "emission": _color(m.get("emission", [0.0, 0.0, 0.0]), _join(path, "emission")),
    }


def _resolve_object(raw: Any, i: int) -> dict:
    path = f"objects[{i}]"
    o = _mapping(raw, path)
    if o.get("transform") is not None:  # nested form: transform: {position, rotation, <size params>}
        tpath = _join(path, "transform")
        tr = _mapping(o.pop("transform"), tpath)
        _check_keys(tr, ("position", "rotation", "radius", "height", "size"), tpath)
        for k, val in tr.items():
            if k in o:
                raise _err(_join(path, k), f"given both in {tpath} and directly")
            o[k] = val
    o.pop("transform", None)
    typ = o.get("type")
    if typ not in OBJECT_TYPES:
        raise _err(_join(path, "type"), f"must be one of {', '.join(OBJECT_TYPES)}, got {typ!r}")
    _check_keys(o, _OBJECT_COMMON + _OBJECT_SHAPE_KEYS[typ], path, what=f"a {typ}")
    name = o.get("name", f"{typ}{i}")
    if not isinstance(name, str):
        raise _err(_join(path, "name"), f"must be a string, got {name!r}")
    out: dict = {
        "type": typ,
        "name": name,
        "position": _vector(o.get("position", [0.0, 0.0, 0.0]), _join(path, "position")),
        "rotation": _vector(o.get("rotation", [0.0, 0.0, 0.0]), _join(path, "rotation")),
    }
    if typ in ("sphere", "cylinder"):
        out["radius"] = _number(o.get("radius", 0.5), _join(path, "radius"), lo=0.0, lo_open=True)
    if typ == "cylinder":
        out["height"] = _number(o.get("height", 1.0), _join(path, "height"), lo=0.0, lo_open=True)
    if typ == "box":
        out["size"] = _vector(o.get("size", [1.0, 1.0, 1.0]), _join(path, "size"), 3, lo=0.0, lo_open=True)
    if typ == "plane":
        out["size"] = _vector(o.get("size", [4.0, 4.0]), _join(path, "size"), 2, lo=0.0, lo_open=True)
    out["material"] = _resolve_material(o.get("material"), _join(path, "material"))
    return out


def _resolve_light(raw: Any, i: int) -> dict:
    path = f"lights[{i}]"
    m = _mapping(raw, path)
    typ = m.get("type", "directional")
    if typ not in LIGHT_TYPES:
        raise _err(_join(path, "type"), f"must be one of {', '.join(LIGHT_TYPES)}, got {typ!r}")
    where = "direction" if typ == "directional" else "position"
    _check_keys(m, ("type", where, "color", "intensity"), path, what=f"a {typ} light")
    if where not in m:
        raise _err(_join(path, where), f"is required for a {typ} light")
    vec = _vector(m[where], _join(path, where))
    if typ == "directional":
        _nonzero(vec, _join(path, where))
    return {
        "type": typ,
        where: vec,
        "color": _color(m.get("color", [1.0, 1.0, 1.0]), _join(path, "color")),
        "intensity": _number(m.get("intensity", 1.0), _join(path, "intensity"), lo=0.0),
    }


def _resolve_cameras(raw: Any) -> dict:
    path = "cameras"
    c = _mapping(raw, path)
    _check_keys(c, _CAMERA_KEYS, path)
    views_raw = _mapping(c.get("views", {}), "cameras.views")
    _check_keys(views_raw, ("train", "val", "test"), "cameras.views")
    views = {}
    for split, default in (("train", 100), ("val", 4), ("test", 20)):
        views[split] = _number(views_raw.get(split, default), f"cameras.views.{split}", lo=0, integer=True)
    if views["train"] < 1:
        raise _err("cameras.views.train", "must be >= 1")
    elev = c.get("elevation_deg", [15.0, 60.0])
    if isinstance(elev, (int, float)) and not isinstance(elev, bool):
        elev = [elev, elev]
    elev = _vector(elev, "cameras.elevation_deg", 2, lo=-89.0, hi=89.0)
    if elev[0] > elev[1]:
        raise _err("cameras.elevation_deg", f"must be [lo, hi] with lo <= hi, got {elev}")
    if "fov_deg" in c and "camera_angle_x" in c:
        raise _err("cameras.fov_deg", "give either fov_deg or camera_angle_x, not both")
    if "fov_deg" in c:
        fov = _number(c["fov_deg"], "cameras.fov_deg", lo=0.0, hi=180.0, lo_open=True, hi_open=True)
        angle = math.radians(fov)
    else:
        angle = _number(c.get("camera_angle_x", BLENDER_CAMERA_ANGLE_X), "cameras.camera_angle_x",
                        lo=0.0, hi=math.pi, lo_open=True, hi_open=True)
    res = c.get("resolution", [64, 64])
    if isinstance(res, (int, float)) and not isinstance(res, bool):
        res = [res, res]
    if isinstance(res, (str, bytes)) or not isinstance(res, Sequence) or len(res) != 2:
        raise _err("cameras.resolution", f"must be an int or [H, W], got {res!r}")
    res = [_number(r, f"cameras.resolution[{k}]", lo=1, integer=True) for k, r in enumerate(res)]
    resolved = {
        "views": views,
        "radius": _number(c.get("radius", 4.0), "cameras.radius", lo=0.0, lo_open=True),
        "elevation_deg": elev,
        "camera_angle_x": angle,
        "resolution": res,
        "target": _vector(c.get("target", [0.0, 0.0, 0.0]), "cameras.target"),
    }
    if "azimuth_deg" in c:  # only when given: an orbit's resolved spec (and its hash) stays as it was
        arc = _vector(c["azimuth_deg"], "cameras.azimuth_deg", 2, lo=-360.0, hi=360.0)
        if not arc[0] < arc[1] <= arc[0] + 360.0:
            raise _err("cameras.azimuth_deg", f"must be [lo, hi] with lo < hi <= lo + 360, got {arc}")
        resolved["azimuth_deg"] = arc
    return resolved


def _resolve_medium(raw: Any, i: int) -> dict:
    path = f"media[{i}]"
    m = _mapping(raw, path)
    typ = m.get("type")
    if typ not in MEDIUM_TYPES:
        raise _err(_join(path, "type"), f"must be one of {', '.join(MEDIUM_TYPES)}, got {typ!r}")
    _check_keys(m, _MEDIUM_KEYS[typ], path, what=f"a {typ} medium")
    out: dict = {
        "type": typ,
        "density": _number(m.get("density", 1.0), _join(path, "density"), lo=0.0),
        "color": _color(m.get("color", [1.0, 1.0, 1.0]), _join(path, "color"), hi=1.0),
    }
    if typ == "fog":
        if m.get("bounds") is not None and m.get("sphere") is not None:
            raise _err(_join(path, "bounds"), "give either bounds or sphere, not both")
        if m.get("bounds") is not None:
            bpath = _join(path, "bounds")
            b = _mapping(m["bounds"], bpath)
            _check_keys(b, ("min", "max"), bpath)
            for k in ("min", "max"):
                if k not in b:
                    raise _err(_join(bpath, k), "is required")
            lo, hi = _vector(b["min"], _join(bpath, "min")), _vector(b["max"], _join(bpath, "max"))
            if any(a >= c for a, c in zip(lo, hi)):
                raise _err(bpath, f"min must be < max on every axis, got min={lo} max={hi}")
            out["bounds"] = {"min": lo, "max": hi}
            out["sphere"] = None
        else:
            spath = _join(path, "sphere")
            s = _mapping(m.get("sphere"), spath)
            _check_keys(s, ("center", "radius"), spath)
            out["bounds"] = None
            out["sphere"] = {
                "center": _vector(s["center"], _join(spath, "center")) if "center" in s else None,
                "radius": _number(s["radius"], _join(spath, "radius"), lo=0.0, lo_open=True)
                if "radius" in s else None,
            }
    elif typ == "gaussian":
        out["center"] = _vector(m.get("center", [0.0, 0.0, 0.0]), _join(path, "center"))
        out["sigma"] = _number(m.get("sigma", 0.3), _join(path, "sigma"), lo=0.0, lo_open=True)
    else:  # slab
        out["center"] = _vector(m.get("center", [0.0, 0.0, 0.0]), _join(path, "center"))
        axis = m.get("axis", "z")
        if axis not in ("x", "y", "z"):
            raise _err(_join(path, "axis"), f"must be one of x, y, z, got {axis!r}")
        out["axis"] = axis
        out["thickness"] = _number(m.get("thickness", 0.2), _join(path, "thickness"), lo=0.0, lo_open=True)
        out["extent"] = _vector(m.get("extent", [2.0, 2.0]), _join(path, "extent"), 2, lo=0.0, lo_open=True)
    return out


# ------------------------------------------------------------------------------------------ bounds
def _rotation_matrix(deg: Sequence[float]) -> list[list[float]]:
    rx, ry, rz = (math.radians(a) for a in deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    # R = Rz @ Ry @ Rx
    return [
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ]


def _apply(rot: list[list[float]], v: Sequence[float]) -> list[float]:
    return [sum(rot[r][c] * v[c] for c in range(3)) for r in range(3)]


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def object_extent(obj: Mapping, center: Sequence[float]) -> float:
    """Distance from ``center`` to the farthest point of a resolved object (planes: clipped to their size)."""
    p = obj["position"]
    if obj["type"] == "sphere":
        return _dist(p, center) + obj["radius"]
    rot = _rotation_matrix(obj["rotation"])
    if obj["type"] == "cylinder":
        axis = _apply(rot, [0.0, 0.0, 1.0])
        best = 0.0
        for s in (-0.5, 0.5):
            cap = [p[k] + s * obj["height"] * axis[k] for k in range(3)]
            v = [cap[k] - center[k] for k in range(3)]
            va = sum(v[k] * axis[k] for k in range(3))
            vp = math.sqrt(max(sum(x * x for x in v) - va * va, 0.0))
            best = max(best, math.sqrt(va * va + (vp + obj["radius"]) ** 2))
        return best
    size = list(obj["size"]) + ([0.0] if obj["type"] == "plane" else [])
    best = 0.0
    for sx in (-0.5, 0.5):
        for sy in (-0.5, 0.5):
            for sz in (-0.5, 0.5):
                corner = _apply(rot, [sx * size[0], sy * size[1], sz * size[2]])
                best = max(best, _dist([p[k] + corner[k] for k in range(3)], center))
    return best


def medium_box(med: Mapping) -> tuple[list[float], list[float]] | None:
    """(min, max) corners of a fog-in-a-box or slab medium; ``None`` for the other kinds."""
    if med["type"] == "fog" and med.get("bounds") is not None:
        return list(med["bounds"]["min"]), list(med["bounds"]["max"])
    if med["type"] == "slab":
        ax = "xyz".index(med["axis"])
        others = [k for k in range(3) if k != ax]
        half = [0.0, 0.0, 0.0]
        half[ax] = 0.5 * med["thickness"]
        half[others[0]], half[others[1]] = 0.5 * med["extent"][0], 0.5 * med["extent"][1]
        c = med["center"]
        return [c[k] - half[k] for k in range(3)], [c[k] + half[k] for k in range(3)]
    return None


def medium_extent(med: Mapping, center: Sequence[float]) -> float:
    box = medium_box(med)
    if box is not None:
        lo, hi = box
        return max(_dist([x, y, z], center) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2]))
    if med["type"] == "gaussian":
        return _dist(med["center"], center) + GAUSSIAN_EXTENT_SIGMAS * med["sigma"]
    s = med["sphere"]  # fog in a sphere
    return _dist(s["center"], center) + s["radius"]


def bounding_radius(resolved: Mapping, include_media: bool = True) -> float:
    """Radius of the sphere about the camera target that holds every object (and medium)."""
    target = resolved["cameras"]["target"]
    r = max((object_extent(o, target) for o in resolved["objects"]), default=0.0)
    if include_media:
        r = max([r] + [medium_extent(m, target) for m in resolved["media"]])
    return r


# ------------------------------------------------------------------------------------------ top level
def resolve_spec(spec: Mapping) -> dict:
    """Validate a scene spec and fill its defaults; returns a canonical JSON-serialisable dict.

    Raises:
        SceneSpecError: naming the offending key path.
    """
    spec = _plain(spec)
    if not isinstance(spec, Mapping):
        raise SceneSpecError(f"scene spec must be a mapping, got {type(spec).__name__}")
    _check_keys(spec, _TOP_KEYS, "")
    name = spec.get("name", "scene")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        raise _err("name", f"must be a non-empty string of letters, digits, '_', '-', '.', got {name!r}")
    description = spec.get("description", "") or ""
    if not isinstance(description, str):
        raise _err("description", f"must be a string, got {description!r}")
    seed = _number(spec.get("seed", 0), "seed", lo=0, integer=True)
    effects = _resolve_effects(spec.get("effects", ["lambert"]))
    ambient = _color(spec.get("ambient", 0.3), "ambient")
    bg = spec.get("background", [1.0, 1.0, 1.0])
    if isinstance(bg, str):
        if bg != "transparent":
            raise _err("background", f"must be [r, g, b] or 'transparent', got {bg!r}")
    else:
        bg = _color(bg, "background", hi=1.0)
    objects_raw = spec.get("objects")
    if isinstance(objects_raw, (str, Mapping)) or not isinstance(objects_raw, Sequence) or not objects_raw:
        raise _err("objects", "must be a non-empty list of objects")
    objects = [_resolve_object(o, i) for i, o in enumerate(objects_raw)]
    lights = [_resolve_light(li, i) for i, li in enumerate(_listed(spec.get("lights", _DEFAULT_LIGHTS), "lights",
                                                                     "lights"))]
    cameras = _resolve_cameras(spec.get("cameras"))
    media = [_resolve_medium(m, i) for i, m in enumerate(_listed(spec.get("media", []) or [], "media", "media"))]
    _check_effects_needed(objects, media, effects)
    resolved = {"name": name, "description": description, "seed": seed, "effects": effects, "ambient": ambient,
                "background": bg, "objects": objects, "lights": lights, "cameras": cameras, "media": media,
                **_resolve_effect_blocks(spec, effects)}
    # fog without bounds fills the objects' bounding sphere about the camera target
    r_objects = bounding_radius(resolved, include_media=False)
    for med in media:
        if med["type"] == "fog" and med["bounds"] is None:
            if med["sphere"]["center"] is None:
                med["sphere"]["center"] = list(cameras["target"])
            if med["sphere"]["radius"] is None:
                med["sphere"]["radius"] = r_objects
    return resolved


def _listed(raw, key: str, what: str) -> Sequence:
    """``raw`` as the list ``key`` must be (None: empty)."""
    if raw is None:
        return []
    if isinstance(raw, (str, Mapping)) or not isinstance(raw, Sequence):
        raise _err(key, f"must be a list of {what}")
    return raw


def _resolve_effects(raw) -> list[str]:
    """The spec's effects, each known and listed once, in :data:`EFFECTS`' order."""
    if raw is None:
        raw = []
    if isinstance(raw, str) or not isinstance(raw, Sequence):
        raise _err("effects", f"must be a list of effect names, got {raw!r}")
    for i, e in enumerate(raw):
        if e not in EFFECTS:
            raise _err(f"effects[{i}]", f"unknown effect {e!r} (known: {', '.join(EFFECTS)})")
    if len(set(raw)) != len(raw):
        raise _err("effects", f"lists an effect twice: {list(raw)}")
    return [e for e in EFFECTS if e in raw]


def _check_effects_needed(objects: list[dict], media: list[dict], effects: list[str]) -> None:
    """The effects the materials and media need are in ``effects``: specular materials need ``specular``,
    translucent ones ``translucency``, media ``volume``."""
    for i, o in enumerate(objects):
        mat = o["material"]
        if mat["specular"] > 0 and "specular" not in effects:
            raise _err(f"objects[{i}].material.specular",
                       f"specular = {mat['specular']:g} > 0 needs effect 'specular' in effects")
        if mat["opacity"] < 1 and "translucency" not in effects:
            raise _err(f"objects[{i}].material.opacity",
                       f"opacity = {mat['opacity']:g} < 1 needs effect 'translucency' in effects")
    if media and "volume" not in effects:
        raise _err("media", "participating media need effect 'volume' in effects")


def _resolve_effect_blocks(spec: Mapping, effects: list[str]) -> dict:
    """The ``noise``, ``antialiasing`` and ``volume`` blocks: each filled with its defaults where its effect is
    on, None where it is off (configuring a block whose effect is off is an error)."""
    blocks: dict = {}
    for key, effect, fields in (
        ("noise", "noise", {"std": 0.02}),
        ("antialiasing", "antialiasing", {"samples": 4}),
        ("volume", "volume", {"steps": 64}),
    ):
        raw = spec.get(key)
        if raw is not None and effect not in effects:
            raise _err(key, f"is configured but effect '{effect}' is not in effects")
        if effect not in effects:
            blocks[key] = None
            continue
        m = _mapping(raw, key)
        _check_keys(m, tuple(fields), key)
        blocks[key] = dict(fields)
        blocks[key].update(m)
    if blocks["noise"] is not None:
        blocks["noise"]["std"] = _number(blocks["noise"]["std"], "noise.std", lo=0.0)
    if blocks["antialiasing"] is not None:
        s = _number(blocks["antialiasing"]["samples"], "antialiasing.samples", lo=1, integer=True)
        if math.isqrt(s) ** 2 != s:
            raise _err("antialiasing.samples", f"must be a perfect square (1, 4, 9, 16, ...), got {s}")
        blocks["antialiasing"]["samples"] = s
    if blocks["volume"] is not None:
        blocks["volume"]["steps"] = _number(blocks["volume"]["steps"], "volume.steps", lo=1, integer=True)
    return blocks
