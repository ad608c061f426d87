"""Built-in procedural scene simulator writing the Blender synthetic NeRF format.

Only the effects a spec lists are simulated: the renderer of a scene is a list of *stage* callables chosen
from its ``effects`` by :func:`build_stages`, so an effect that is not listed never runs (no
compute-and-discard). Everything is vectorised with torch (float64) over all the rays of one view.

Stages, in order (``name`` -> when it runs):

* ``rays``          pixel-centre primary rays from :func:`nerf_lab.engine.cameras.rays_from_pose`  (no antialiasing)
  ``antialiasing``  ``samples`` stratified, seeded-jittered rays per pixel, plus pixel-centre depth rays
* ``intersect``     nearest hit per ray                                                       (no translucency)
  ``translucency``  every object's first hit per ray, sorted front to back, cut after the first opaque one
* ``unlit``         colour = albedo                                                            (no lambert)
  ``lambert``       albedo * (ambient + sum_l vis_l * max(N.L, 0) * E_l)
* ``shadows``       shadow rays from each lit hit toward each light (vis_l; translucent occluders pass 1-opacity)
* ``specular``      Blinn-Phong  specular * max(N.H, 0)^shininess * vis_l * E_l  (view-dependent)
* ``composite``     surfaces alpha-composited front to back                                   (no volume)
  ``volume``        surfaces and media composited together along each ray
* ``resolve``       supersamples averaged; premultiplied -> straight RGB
* ``noise``         seeded Gaussian sensor noise on the RGB (not alpha), clipped to [0, 1]

Emission is part of every material and is added to the surface colour. Media are emission-absorption
(constant colour per medium, unlit, no shadows cast). Per interval their optical depth is the closed form
(uniform fog / slab: sigma * chord length; Gaussian blob: erf), so transmittance is exact; the colour is exact
wherever one medium is present and converges with ``volume.steps`` where media of different colours overlap.

Output encoding (per view ``<split>/r_<k>``):

* ``r_<k>.png``       RGBA 8-bit; alpha = coverage (1 on opaque hits, 0 where no hit, fractional for translucent
  surfaces / media / antialiased edges); RGB is *straight* (un-premultiplied, like Blender). Where alpha is 0
  the RGB holds the background colour (black for a transparent background). A reader blends
  ``rgb * a + bg * (1 - a)`` onto ``scene.json["background"]``.
* ``r_<k>_depth.npy`` float32 (H, W): distance t along the unit pixel-centre ray to the first surface at which the
  accumulated surface alpha reaches 0.5 (the first hit for opaque scenes); **0 where there is no such surface**.
  Media are ignored for depth.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from nerf_lab.engine.cameras import focal_from_fov, rays_from_pose, spherical_pose
from nerf_lab.data.scene_spec import (
    EFFECTS,
    SceneSpecError,
    _rotation_matrix,
    bounding_radius,
    medium_box,
    resolve_spec,
)

__all__ = [
    "EFFECTS",
    "GENERATOR_VERSION",
    "RAY_KINDS",
    "SceneSpecError",
    "STATS",
    "build_stages",
    "camera_poses",
    "ensure_scene",
    "render_view",
    "resolve_spec",
    "scene_hash",
    "scene_settings",
    "simulate_scene",
    "stage_names",
]

GENERATOR_VERSION = "nerf_lab.simulator/1"
RAY_KINDS = ("primary", "depth", "shadow", "volume")
SPLITS = ("train", "val", "test")
NEAR_EPS = 0.05
T_MIN = 1e-9
SHADOW_OFFSET = 1e-6
BIG = 1e6
GAUSSIAN_MARCH_SIGMAS = 4.0
DT = torch.float64

# Module-level statistics: ``generated`` counts simulate_scene runs in this process, ``last_rays`` the ray
# counts of the most recent simulate_scene (also written to scene.json["rays"]).
STATS: dict[str, Any] = {"generated": 0, "last_rays": None}


# ================================================================================================ scene
@dataclass
class _Object:
    type: str
    p: Tensor  # (3,)
    R: Tensor  # (3, 3) local -> world
    radius: float = 0.0
    height: float = 0.0
    size: Tensor | None = None


@dataclass
class _Scene:
    spec: dict
    objects: list[_Object]
    albedo: Tensor  # (K, 3)
    specular: Tensor  # (K,)
    shininess: Tensor  # (K,)
    opacity: Tensor  # (K,)
    emission: Tensor  # (K, 3)
    ambient: Tensor  # (3,)
    lights: list[dict]
    background: Tensor | None  # (3,) or None (transparent)


def _build_scene(resolved: dict) -> _Scene:
    objs = []
    for o in resolved["objects"]:
        R = torch.tensor(_rotation_matrix(o["rotation"]), dtype=DT)
        obj = _Object(o["type"], torch.tensor(o["position"], dtype=DT), R)
        if o["type"] in ("sphere", "cylinder"):
            obj.radius = o["radius"]
        if o["type"] == "cylinder":
            obj.height = o["height"]
        if o["type"] in ("box", "plane"):
            obj.size = torch.tensor(o["size"], dtype=DT)
        objs.append(obj)
    mats = [o["material"] for o in resolved["objects"]]
    lights = []
    for li in resolved["lights"]:
        e = torch.tensor(li["color"], dtype=DT) * li["intensity"]
        if li["type"] == "directional":
            d = torch.tensor(li["direction"], dtype=DT)
            lights.append({"type": "directional", "dir": d / d.norm(), "E": e})
        else:
            lights.append({"type": "point", "pos": torch.tensor(li["position"], dtype=DT), "E": e})
    bg = resolved["background"]
    return _Scene(
        spec=resolved,
        objects=objs,
        albedo=torch.tensor([m["albedo"] for m in mats], dtype=DT),
        specular=torch.tensor([m["specular"] for m in mats], dtype=DT),
        shininess=torch.tensor([m["shininess"] for m in mats], dtype=DT),
        opacity=torch.tensor([m["opacity"] for m in mats], dtype=DT),
        emission=torch.tensor([m["emission"] for m in mats], dtype=DT),
        ambient=torch.tensor(resolved["ambient"], dtype=DT),
        lights=lights,
        background=None if bg == "transparent" else torch.tensor(bg, dtype=DT),
    )


# ========================================================================================= intersection
def _safe_div(num: Tensor, den: Tensor) -> Tensor:
    den = torch.where(den.abs() < 1e-30, torch.where(den < 0, -1e-30, 1e-30).to(den), den)
    return num / den


def _pick_t(*cands: Tensor) -> tuple[Tensor, Tensor]:
    """Smallest candidate t > T_MIN (inf when none) and which candidate it was."""
    c = torch.stack(cands, dim=-1)
    c = torch.where(c > T_MIN, c, torch.full_like(c, math.inf))
    return c.min(dim=-1)


def _hit_sphere(obj: _Object, o: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
    oc = o - obj.p
    b = (oc * d).sum(-1)
    c = (oc * oc).sum(-1) - obj.radius**2
    disc = b * b - c
    s = disc.clamp_min(0).sqrt()
    t, _ = _pick_t(-b - s, -b + s)
    t = torch.where(disc >= 0, t, torch.full_like(t, math.inf))
    tf = torch.where(torch.isfinite(t), t, torch.zeros_like(t))
    n = (oc + tf[:, None] * d) / obj.radius
    return t, n


def _hit_box(obj: _Object, ol: Tensor, dl: Tensor) -> tuple[Tensor, Tensor]:
    h = 0.5 * obj.size
    t0, t1 = _safe_div(-h - ol, dl), _safe_div(h - ol, dl)
    tn, ia = torch.minimum(t0, t1).max(dim=-1)
    tf, ib = torch.maximum(t0, t1).min(dim=-1)
    hit = (tf >= tn) & (tf > T_MIN)
    entering = tn > T_MIN
    t = torch.where(hit, torch.where(entering, tn, tf), torch.full_like(tn, math.inf))
    axis = torch.where(entering, ia, ib)
    dsign = torch.sign(dl.gather(-1, axis[:, None]))[:, 0]
    sign = torch.where(entering, -dsign, dsign)
    n = torch.nn.functional.one_hot(axis, 3).to(DT) * sign[:, None]
    return t, n


def _hit_cylinder(obj: _Object, ol: Tensor, dl: Tensor) -> tuple[Tensor, Tensor]:
    r, hh = obj.radius, 0.5 * obj.height
    ox, oy, oz = ol.unbind(-1)
    dx, dy, dz = dl.unbind(-1)
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r * r
    disc = b * b - a * c
    side_ok = (a > 1e-18) & (disc >= 0)
    s = disc.clamp_min(0).sqrt()
    inf = torch.full_like(a, math.inf)
    cands = []
    for ts in (_safe_div(-b - s, a), _safe_div(-b + s, a)):
        z = oz + ts * dz
        cands.append(torch.where(side_ok & (z.abs() <= hh), ts, inf))
    for zc in (-hh, hh):
        tc = _safe_div(zc - oz, dz)
        x, y = ox + tc * dx, oy + tc * dy
        cands.append(torch.where((dz != 0) & (x * x + y * y <= r * r), tc, inf))
    t, k = _pick_t(*cands)
    tf = torch.where(torch.isfinite(t), t, torch.zeros_like(t))
    px, py = ox + tf * dx, oy + tf * dy
    zero = torch.zeros_like(px)
    side_n = torch.stack([px / r, py / r, zero], -1)
    cap_n = torch.stack([zero, zero, torch.where(k == 2, -1.0, 1.0).to(DT)], -1)
    n = torch.where((k < 2)[:, None], side_n, cap_n)
    return t, n


def _hit_plane(obj: _Object, ol: Tensor, dl: Tensor) -> tuple[Tensor, Tensor]:
    t = _safe_div(-ol[:, 2], dl[:, 2])
    x, y = ol[:, 0] + t * dl[:, 0], ol[:, 1] + t * dl[:, 1]
    ok = (dl[:, 2] != 0) & (t > T_MIN) & (x.abs() <= 0.5 * obj.size[0]) & (y.abs() <= 0.5 * obj.size[1])
    t = torch.where(ok, t, torch.full_like(t, math.inf))
    n = torch.zeros_like(ol)
    n[:, 2] = 1.0
    return t, n


_LOCAL_HITS = {"box": _hit_box, "cylinder": _hit_cylinder, "plane": _hit_plane}


def _intersect_all(scene: _Scene, o: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
    """First hit t of every object along every ray and its world normal facing the ray.

    Returns:
        t: (N, K), inf where the ray misses; n: (N, K, 3).
    """
    ts, ns = [], []
    for obj in scene.objects:
        if obj.type == "sphere":
            t, n = _hit_sphere(obj, o, d)
        else:
            ol, dl = (o - obj.p) @ obj.R, d @ obj.R  # world -> local (R^T v as rows)
            t, nl = _LOCAL_HITS[obj.type](obj, ol, dl)
            n = nl @ obj.R.T
        n = torch.where(((n * d).sum(-1) > 0)[:, None], -n, n)
        ts.append(t)
        ns.append(n)
    return torch.stack(ts, 1), torch.stack(ns, 1)


@dataclass
class _Layers:
    """Surface hits per ray, front to back: t (N, L), obj (N, L), n (N, L, 3), valid (N, L)."""

    t: Tensor
    obj: Tensor
    n: Tensor
    valid: Tensor


def _layers_nearest(scene: _Scene, o: Tensor, d: Tensor) -> _Layers:
    t, n = _intersect_all(scene, o, d)
    tmin, k = t.min(dim=1)
    nn = n.gather(1, k[:, None, None].expand(-1, 1, 3))
    return _Layers(tmin[:, None], k[:, None], nn, torch.isfinite(tmin)[:, None])


def _layers_sorted(scene: _Scene, o: Tensor, d: Tensor) -> _Layers:
    t, n = _intersect_all(scene, o, d)
    ts, order = torch.sort(t, dim=1, stable=True)
    ns = n.gather(1, order[..., None].expand(-1, -1, 3))
    valid = torch.isfinite(ts)
    opaque = (valid & (scene.opacity[order] >= 1.0)).to(torch.int64)
    behind_opaque = (torch.cumsum(opaque, 1) - opaque) > 0
    return _Layers(ts, order, ns, valid & ~behind_opaque)


def _layer_depth(scene: _Scene, layers: _Layers) -> Tensor:
    """t at which the accumulated surface alpha first reaches 0.5, 0 where it never does."""
    alpha = scene.opacity[layers.obj] * layers.valid
    acc = 1.0 - torch.cumprod(1.0 - alpha, dim=1)
    reached = acc >= 0.5 - 1e-12
    first = torch.argmax(reached.to(torch.int64), dim=1)
    any_ = reached.any(dim=1)
    t = layers.t.gather(1, first[:, None])[:, 0]
    return torch.where(any_, t, torch.zeros_like(t))


# ============================================================================================== media
def _box_chord(o: Tensor, d: Tensor, lo: Tensor, hi: Tensor) -> tuple[Tensor, Tensor]:
    t0, t1 = _safe_div(lo - o, d), _safe_div(hi - o, d)
    tn = torch.minimum(t0, t1).max(-1).values.clamp_min(0.0)
    tf = torch.maximum(t0, t1).min(-1).values
    ok = tf > tn
    return torch.where(ok, tn, 0.0), torch.where(ok, tf, 0.0)


def _sphere_chord(o: Tensor, d: Tensor, c: Tensor, r: float) -> tuple[Tensor, Tensor]:
    oc = o - c
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - r * r)
    s = disc.clamp_min(0).sqrt()
    tn, tf = (-b - s).clamp_min(0.0), -b + s
    ok = (disc > 0) & (tf > tn)
    return torch.where(ok, tn, 0.0), torch.where(ok, tf, 0.0)


class _Medium:
    """One analytic density field: ``chord`` (where to march) and closed-form optical depth over [a, b]."""

    def __init__(self, m: dict):
        self.spec = m
        self.color = torch.tensor(m["color"], dtype=DT)
        self.density = m["density"]
        box = medium_box(m)
        self.box = None if box is None else (torch.tensor(box[0], dtype=DT), torch.tensor(box[1], dtype=DT))
        if m["type"] == "fog" and box is None:
            self.sphere = (torch.tensor(m["sphere"]["center"], dtype=DT), m["sphere"]["radius"])
        elif m["type"] == "gaussian":
            self.center, self.sigma = torch.tensor(m["center"], dtype=DT), m["sigma"]

    def chord(self, o: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        if self.box is not None:
            return _box_chord(o, d, *self.box)
        if self.spec["type"] == "fog":
            return _sphere_chord(o, d, *self.sphere)
        return _sphere_chord(o, d, self.center, GAUSSIAN_MARCH_SIGMAS * self.sigma)

    def cumulative(self, o: Tensor, d: Tensor, t: Tensor) -> Tensor:
        """Optical depth from t = 0 (up to a per-ray constant) to each t (N, M) along rays (o, d) (N, 3), in
        closed form: tau over [a, b] = cumulative(b) - cumulative(a)."""
        if self.spec["type"] == "gaussian":
            s = self.sigma
            oc = self.center - o
            t0 = (oc * d).sum(-1, keepdim=True)
            b2 = ((oc * oc).sum(-1, keepdim=True) - t0 * t0).clamp_min(0.0)
            k = self.density * s * math.sqrt(math.pi / 2.0) * torch.exp(-b2 / (2 * s * s))
            return k * torch.erf((t - t0) / (s * math.sqrt(2.0)))
        tin, tout = self.chord(o, d)  # uniform density on the chord [tin, tout]
        return self.density * (torch.minimum(t, tout[:, None]) - tin[:, None]).clamp_min(0.0)


# ============================================================================================== stages
@dataclass
class _View:
    """Everything one view's stages read and write."""

    scene: _Scene
    c2w: Tensor
    H: int
    W: int
    key: tuple
    counts: dict
    spp: int = 1
    origins: Tensor | None = None  # (N, 3) N = H * W * spp, pixel-major
    dirs: Tensor | None = None
    depth_origins: Tensor | None = None  # separate pixel-centre rays for depth (antialiasing)
    depth_dirs: Tensor | None = None
    layers: _Layers | None = None
    depth: Tensor | None = None  # (H*W,)
    # shading points (M = number of valid layer entries)
    sel: tuple[Tensor, Tensor] | None = None
    points: Tensor | None = None
    normals: Tensor | None = None
    view: Tensor | None = None
    obj: Tensor | None = None
    light_dirs: list[Tensor] = field(default_factory=list)
    light_E: list[Tensor] = field(default_factory=list)
    light_dist: list[Tensor] = field(default_factory=list)
    visibility: list[Tensor] | None = None
    radiance: Tensor | None = None  # (M, 3)
    premult: Tensor | None = None  # (N, 3)
    alpha: Tensor | None = None  # (N,)
    rgb: Tensor | None = None  # (H, W, 3) straight
    alpha_img: Tensor | None = None  # (H, W)


def _generator(seed: int, *keys: Any) -> torch.Generator:
    h = hashlib.sha256(json.dumps([seed, *keys]).encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(h[:8], "little") & ((1 << 63) - 1))


def _focal(v: _View) -> float:
    return focal_from_fov(v.scene.spec["cameras"]["camera_angle_x"], v.W)


def _stage_rays(v: _View) -> None:
    o, d = rays_from_pose(v.c2w, v.H, v.W, _focal(v))
    d = d.reshape(-1, 3).to(DT)
    v.origins, v.dirs = o.reshape(-1, 3).to(DT), d / d.norm(dim=-1, keepdim=True)
    v.counts["primary"] += v.origins.shape[0]


def _stage_antialiasing(v: _View) -> None:
    spp = v.scene.spec["antialiasing"]["samples"]
    n = math.isqrt(spp)
    g = _generator(v.scene.spec["seed"], "antialiasing", *v.key)
    jitter = torch.rand((v.H, v.W, spp, 2), generator=g, dtype=DT)
    a, b = torch.meshgrid(torch.arange(n, dtype=DT), torch.arange(n, dtype=DT), indexing="ij")
    strata = torch.stack([b.reshape(-1), a.reshape(-1)], -1)  # (spp, 2) = (column, row) stratum
    u = (strata + jitter) / n  # (H, W, spp, 2) offsets inside the pixel
    j, i = torch.meshgrid(torch.arange(v.H, dtype=DT), torch.arange(v.W, dtype=DT), indexing="ij")
    f = _focal(v)
    x = (i[..., None] + u[..., 0] - 0.5 * v.W) / f
    y = -(j[..., None] + u[..., 1] - 0.5 * v.H) / f
    cam = torch.stack([x, y, -torch.ones_like(x)], -1).reshape(-1, 3)
    c2w = v.c2w.to(DT)
    d = cam @ c2w[:3, :3].T
    v.dirs = d / d.norm(dim=-1, keepdim=True)
    v.origins = c2w[:3, 3].expand_as(v.dirs)
    v.spp = spp
    v.counts["primary"] += v.origins.shape[0]
    o, d = rays_from_pose(v.c2w, v.H, v.W, f)
    d = d.reshape(-1, 3).to(DT)
    v.depth_origins, v.depth_dirs = o.reshape(-1, 3).to(DT), d / d.norm(dim=-1, keepdim=True)
    v.counts["depth"] += v.depth_origins.shape[0]


def _prepare_shading(v: _View) -> None:
    s = v.scene
    L = v.layers
    ray, lay = L.valid.nonzero(as_tuple=True)
    v.sel = (ray, lay)
    v.view = v.dirs[ray]
    v.points = v.origins[ray] + L.t[ray, lay][:, None] * v.view
    v.normals = L.n[ray, lay]
    v.obj = L.obj[ray, lay]
    v.radiance = s.emission[v.obj].clone()
    for light in s.lights:
        if light["type"] == "directional":
            v.light_dirs.append(light["dir"].expand_as(v.points))
            v.light_E.append(light["E"].expand_as(v.points))
            v.light_dist.append(torch.full((v.points.shape[0],), math.inf, dtype=DT))
        else:
            vec = light["pos"] - v.points
            dist = vec.norm(dim=-1)
            v.light_dirs.append(vec / dist[:, None])
            v.light_E.append(light["E"] / (dist * dist)[:, None])
            v.light_dist.append(dist)
    if v.depth_origins is not None:
        multi = "translucency" in s.spec["effects"]
        dl = (_layers_sorted if multi else _layers_nearest)(s, v.depth_origins, v.depth_dirs)
        v.depth = _layer_depth(s, dl)
    else:
        v.depth = _layer_depth(s, L)


def _stage_intersect(v: _View) -> None:
    v.layers = _layers_nearest(v.scene, v.origins, v.dirs)
    _prepare_shading(v)


def _stage_translucency(v: _View) -> None:
    v.layers = _layers_sorted(v.scene, v.origins, v.dirs)
    _prepare_shading(v)


def _stage_shadows(v: _View) -> None:
    s = v.scene
    translucent = "translucency" in s.spec["effects"]
    v.visibility = []
    for ldir, dist in zip(v.light_dirs, v.light_dist):
        vis = torch.zeros(v.points.shape[0], dtype=DT)
        lit = (v.normals * ldir).sum(-1) > 0  # only points the light can reach get a shadow ray
        idx = lit.nonzero(as_tuple=True)[0]
        if idx.numel():
            origin = v.points[idx] + SHADOW_OFFSET * v.normals[idx]
            t, _ = _intersect_all(s, origin, ldir[idx])
            blocked = t < dist[idx, None]
            if translucent:
                vis[idx] = torch.prod(1.0 - s.opacity[None, :] * blocked, dim=1)
            else:
                vis[idx] = (~blocked.any(dim=1)).to(DT)
            v.counts["shadow"] += idx.numel()
        v.visibility.append(vis)


def _stage_unlit(v: _View) -> None:
    v.radiance = v.radiance + v.scene.albedo[v.obj]


def _stage_lambert(v: _View) -> None:
    s = v.scene
    irr = s.ambient.expand_as(v.points).clone()
    for k, (ldir, E) in enumerate(zip(v.light_dirs, v.light_E)):
        ndl = (v.normals * ldir).sum(-1).clamp_min(0.0)
        term = ndl[:, None] * E
        if v.visibility is not None:
            term = term * v.visibility[k][:, None]
        irr = irr + term
    v.radiance = v.radiance + s.albedo[v.obj] * irr


def _stage_specular(v: _View) -> None:
    s = v.scene
    ks, shin = s.specular[v.obj], s.shininess[v.obj]
    for k, (ldir, E) in enumerate(zip(v.light_dirs, v.light_E)):
        h = ldir - v.view
        h = h / h.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        ndh = (v.normals * h).sum(-1).clamp_min(0.0)
        front = ((v.normals * ldir).sum(-1) > 0).to(DT)
        w = ks * ndh.pow(shin) * front
        if v.visibility is not None:
            w = w * v.visibility[k]
        v.radiance = v.radiance + w[:, None] * E


def _surface_layers(v: _View) -> tuple[Tensor, Tensor]:
    """Per-layer alpha (N, L) and clipped colour (N, L, 3)."""
    L = v.layers
    alpha = v.scene.opacity[L.obj] * L.valid
    color = torch.zeros(L.t.shape + (3,), dtype=DT)
    color[v.sel] = v.radiance.clamp(0.0, 1.0)
    return alpha, color


def _composite(alpha: Tensor, color: Tensor) -> tuple[Tensor, Tensor]:
    trans = torch.cumprod(1.0 - alpha, dim=1)
    excl = torch.cat([torch.ones_like(trans[:, :1]), trans[:, :-1]], dim=1)
    w = alpha * excl
    return (w[..., None] * color).sum(1), 1.0 - trans[:, -1]


def _stage_composite(v: _View) -> None:
    v.premult, v.alpha = _composite(*_surface_layers(v))


def _stage_volume(v: _View) -> None:
    """Surfaces and media along each ray. The ray is cut at the surface hits and at ``steps`` uniform edges
    over the media's chord; per interval each medium's optical depth is closed form (exact transmittance)
    and its colour is tau-weighted (exact with one medium per interval). Rays that miss every medium are
    composited like ``composite``."""
    s = v.scene
    media = [_Medium(m) for m in s.spec["media"]]
    s_alpha, s_color = _surface_layers(v)
    v.premult, v.alpha = _composite(s_alpha, s_color)
    if not media:
        return
    o_all, d_all = v.origins, v.dirs
    chords = [m.chord(o_all, d_all) for m in media]
    tin = torch.stack([c[0] for c in chords], 1)
    tout = torch.stack([c[1] for c in chords], 1)
    has = tout > tin
    marched = has.any(1)
    rays = marched.nonzero(as_tuple=True)[0]
    v.counts["volume"] += int(rays.numel())
    if rays.numel() == 0:
        return
    o, d = o_all[rays], d_all[rays]
    N, steps = rays.numel(), s.spec["volume"]["steps"]
    lo = torch.where(has[rays], tin[rays], math.inf).min(1).values
    hi = torch.where(has[rays], tout[rays], -math.inf).max(1).values
    grid = lo[:, None] + (hi - lo)[:, None] * torch.linspace(0.0, 1.0, steps + 1, dtype=DT)[None, :]
    L = v.layers
    Ls = L.t.shape[1]
    surf_t = torch.where(L.valid[rays], L.t[rays], BIG)
    edges = torch.cat([torch.zeros(N, 1, dtype=DT), grid, surf_t, torch.full((N, 1), BIG, dtype=DT)], 1)
    layer_id = torch.cat([torch.full((steps + 2,), Ls, dtype=torch.int64), torch.arange(Ls), torch.tensor([Ls])])
    edges, perm = torch.sort(edges, dim=1, stable=True)
    lid = layer_id[perm]  # layer at each edge, Ls = none
    a_edge = torch.cat([s_alpha[rays], torch.zeros(N, 1, dtype=DT)], 1).gather(1, lid)  # (N, E)
    surf_incl = torch.cumprod(1.0 - a_edge, dim=1)  # surface transmittance just past each edge
    surf_excl = torch.cat([torch.ones(N, 1, dtype=DT), surf_incl[:, :-1]], 1)
    cums = [m.cumulative(o, d, edges) for m in media]  # (N, E) each
    taus = [(c[:, 1:] - c[:, :-1]).clamp_min(0.0) for c in cums]  # (N, E-1) per medium
    tau = torch.stack(taus, 0).sum(0)
    med_T = torch.exp(-torch.cat([torch.zeros(N, 1, dtype=DT), torch.cumsum(tau, 1)], 1))  # at each edge
    w_surf = surf_excl * med_T * a_edge  # (N, E)
    w_int = surf_incl[:, :-1] * med_T[:, :-1] * -torch.expm1(-tau)  # (N, E-1)
    w_layer = torch.zeros(N, Ls + 1, dtype=DT).scatter_add_(1, lid, w_surf)[:, :Ls]
    premult = (w_layer[..., None] * s_color[rays]).sum(1)
    share = w_int / tau.clamp_min(1e-300)
    for t_m, m in zip(taus, media):
        premult = premult + (share * t_m).sum(1, keepdim=True) * m.color
    v.premult = v.premult.index_copy(0, rays, premult)
    v.alpha = v.alpha.index_copy(0, rays, 1.0 - surf_incl[:, -1] * med_T[:, -1])


def _stage_resolve(v: _View) -> None:
    premult = v.premult.reshape(v.H, v.W, v.spp, 3).mean(2)
    alpha = v.alpha.reshape(v.H, v.W, v.spp).mean(2)
    bg = v.scene.background if v.scene.background is not None else torch.zeros(3, dtype=DT)
    straight = premult / alpha.clamp_min(1e-12)[..., None]
    v.rgb = torch.where((alpha > 0)[..., None], straight, bg).clamp(0.0, 1.0)
    v.alpha_img = alpha.clamp(0.0, 1.0)


def _stage_noise(v: _View) -> None:
    g = _generator(v.scene.spec["seed"], "noise", *v.key)
    std = v.scene.spec["noise"]["std"]
    v.rgb = (v.rgb + std * torch.randn(v.rgb.shape, generator=g, dtype=DT)).clamp(0.0, 1.0)


def build_stages(spec: Mapping) -> list[tuple[str, Callable[[_View], None]]]:
    """The renderer of a scene: ``(name, stage)`` pairs chosen from its effects, run in order per view."""
    r = _resolved(spec)
    fx = set(r["effects"])
    stages: list[tuple[str, Callable[[_View], None]]] = []
    stages.append(("antialiasing", _stage_antialiasing) if "antialiasing" in fx else ("rays", _stage_rays))
    stages.append(("translucency", _stage_translucency) if "translucency" in fx else ("intersect", _stage_intersect))
    if "shadows" in fx:
        stages.append(("shadows", _stage_shadows))
    stages.append(("lambert", _stage_lambert) if "lambert" in fx else ("unlit", _stage_unlit))
    if "specular" in fx:
        stages.append(("specular", _stage_specular))
    stages.append(("volume", _stage_volume) if "volume" in fx else ("composite", _stage_composite))
    stages.append(("resolve", _stage_resolve))
    if "noise" in fx:
        stages.append(("noise", _stage_noise))
    return stages


def stage_names(spec: Mapping) -> list[str]:
    return [name for name, _ in build_stages(spec)]


def _resolved(spec: Mapping) -> dict:
    return resolve_spec(spec)  # idempotent on an already-resolved spec, and cheap


# ============================================================================================ rendering
@contextmanager
def _single_thread():
    """Views are small (a few thousand rays): intra-op threads only add overhead (and contend on a shared
    machine), and one thread keeps every reduction in a fixed order. The caller's setting is restored."""
    before = torch.get_num_threads()
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def render_view(spec: Mapping, c2w: Tensor, key: tuple = ("view", 0), counts: dict | None = None,
                _cache: dict | None = None) -> dict:
    """Render one camera of a scene.

    Args:
        spec: a scene spec (resolved or not).
        c2w: (4, 4) camera-to-world (Blender convention).
        key: seeds the per-view randomness (antialiasing jitter, noise), e.g. ``("train", 3)``.
        counts: ray counters to add to (a dict over :data:`RAY_KINDS`); a fresh one when ``None``.

    Returns:
        ``{"rgb": (H, W, 3) float64 straight RGB in [0, 1], "alpha": (H, W) float64, "depth": (H, W) float32,
        "rays": counts}`` as numpy arrays.
    """
    if _cache is not None and "scene" in _cache:
        scene, stages = _cache["scene"], _cache["stages"]
    else:
        r = _resolved(spec)
        scene, stages = _build_scene(r), build_stages(r)
        if _cache is not None:
            _cache.update(scene=scene, stages=stages)
    H, W = scene.spec["cameras"]["resolution"]
    counts = counts if counts is not None else {k: 0 for k in RAY_KINDS}
    v = _View(scene=scene, c2w=torch.as_tensor(c2w, dtype=DT), H=H, W=W, key=tuple(key), counts=counts)
    with _single_thread():
        for _, stage in stages:
            stage(v)
    return {
        "rgb": v.rgb.numpy(),
        "alpha": v.alpha_img.numpy(),
        "depth": v.depth.reshape(H, W).to(torch.float32).numpy(),
        "rays": counts,
    }


def camera_poses(spec: Mapping) -> dict[str, Tensor]:
    """c2w (n, 4, 4) float64 per split: stratified-random elevation, evenly spaced azimuth (round the circle,
    or over ``cameras.azimuth_deg``'s arc) with a random per-split offset, all seeded from the spec seed. Raises if two cameras (any splits) coincide."""
    r = _resolved(spec)
    cam = r["cameras"]
    lo, hi = (math.radians(x) for x in cam["elevation_deg"])
    poses = {}
    for split in SPLITS:
        n = cam["views"][split]
        g = _generator(r["seed"], "poses", split)
        offset = float(torch.rand((), generator=g, dtype=DT))
        strata = torch.randperm(n, generator=g).to(DT) if n else torch.zeros(0, dtype=DT)
        u = (strata + torch.rand(n, generator=g, dtype=DT)) / max(n, 1)
        elev = lo + (hi - lo) * u
        if "azimuth_deg" in cam:  # an arc: evenly spread over it, each split offset by its own fraction
            a0, a1 = (math.radians(x) for x in cam["azimuth_deg"])
            az = a0 + (a1 - a0) * (torch.arange(n, dtype=DT) + offset) / max(n, 1)
        else:
            az = 2.0 * math.pi * (torch.arange(n, dtype=DT) + offset) / max(n, 1)
        mats = [spherical_pose(float(a), float(e), cam["radius"], tuple(cam["target"])) for a, e in zip(az, elev)]
        poses[split] = torch.stack(mats) if mats else torch.zeros(0, 4, 4, dtype=DT)
    eyes = torch.cat([p[:, :3, 3] for p in poses.values()])
    if eyes.shape[0] > 1:
        dist = torch.cdist(eyes, eyes) + torch.eye(eyes.shape[0], dtype=DT) * 1e9
        if float(dist.min()) < 1e-6:
            raise RuntimeError("camera sampling produced two identical poses; change the seed or the views")
    return poses


# ============================================================================================ settings
def scene_settings(spec: Mapping) -> dict:
    """Settings a NeRF run derives from the scene: background (None when transparent), use_viewdirs (True only
    with a view-dependent effect, i.e. ``specular``), near / far from the bounding sphere (objects, planes
    clipped to their size, media) about the orbit target and the orbit radius, and ``aabb`` (the box about
    that sphere, 5% wider, for an occupancy grid or a hash grid)."""
    r = _resolved(spec)
    R = bounding_radius(r, include_media=True)
    radius = r["cameras"]["radius"]
    bg = r["background"]
    target = [float(c) for c in r["cameras"]["target"]]
    half = 1.05 * R
    return {
        "background": None if bg == "transparent" else [float(c) for c in bg],
        "use_viewdirs": "specular" in r["effects"],
        "near": float(max(NEAR_EPS, radius - R)),
        "far": float(radius + R),
        "aabb": [c - half for c in target] + [c + half for c in target],
    }


def scene_hash(spec: Mapping) -> str:
    """sha256 of the resolved spec and generator version (hex)."""
    r = _resolved(spec)
    text = json.dumps({"generator": GENERATOR_VERSION, "spec": r}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


# ============================================================================================== writer
def _write_png(path: Path, rgb: np.ndarray, alpha: np.ndarray) -> None:
    from PIL import Image

    rgba = np.concatenate([rgb, alpha[..., None]], axis=-1)
    img = np.clip(np.rint(rgba * 255.0), 0, 255).astype(np.uint8)
    # PIL with fixed settings: no metadata, deterministic zlib stream
    Image.fromarray(img, mode="RGBA").save(path, format="PNG", compress_level=6, optimize=False)


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n")


def simulate_scene(spec: Mapping, out_dir: str | Path, progress: bool = False) -> Path:
    """Render every view of a scene into ``out_dir`` in the Blender synthetic format; returns ``out_dir``.

    Writes ``transforms_{train,val,test}.json``, ``<split>/r_<k>.png`` (RGBA, straight RGB, alpha = coverage),
    ``<split>/r_<k>_depth.npy`` (float32, 0 = no hit) and ``scene.json`` (resolved spec, effects, stages,
    ray counts, settings, generator version). Same spec -> bit-identical files.
    """
    r = _resolved(spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    poses = camera_poses(r)
    counts = {k: 0 for k in RAY_KINDS}
    cache: dict = {}
    angle = r["cameras"]["camera_angle_x"]
    t_start = time.perf_counter()
    for split in SPLITS:
        (out / split).mkdir(exist_ok=True)
        frames = []
        for k, c2w in enumerate(poses[split]):
            res = render_view(r, c2w, key=(split, k), counts=counts, _cache=cache)
            _write_png(out / split / f"r_{k}.png", res["rgb"], res["alpha"])
            np.save(out / split / f"r_{k}_depth.npy", res["depth"])
            frames.append({"file_path": f"./{split}/r_{k}", "transform_matrix": c2w.tolist()})
        _write_json(out / f"transforms_{split}.json", {"camera_angle_x": angle, "frames": frames})
        if progress:
            print(f"[simulate] {r['name']}: {split} {len(frames)} views "
                  f"({time.perf_counter() - t_start:.2f}s)", file=sys.stderr, flush=True)
    _write_json(out / "scene.json", {
        "generator": GENERATOR_VERSION,
        "name": r["name"],
        "hash": scene_hash(r)[:12],
        "effects": list(r["effects"]),
        "stages": stage_names(r),
        "rays": dict(counts),
        "background": r["background"],
        "settings": scene_settings(r),
        "views": dict(r["cameras"]["views"]),
        "resolution": list(r["cameras"]["resolution"]),
        "encoding": {
            "rgb": "straight (un-premultiplied) values as rendered (no gamma), 8-bit PNG; background colour where alpha=0",
            "alpha": "coverage in [0, 1] (1 opaque hit, 0 no hit, fractional for translucency/media/AA edges)",
            "depth": "float32 .npy, distance t along the unit pixel-centre ray to the first surface where the "
                     "accumulated surface alpha reaches 0.5; 0 where there is none; media ignored",
        },
        "spec": r,
    })
    STATS["generated"] += 1
    STATS["last_rays"] = dict(counts)
    return out


def ensure_scene(spec: Mapping, cache_dir: str | Path) -> Path:
    """Generate a scene once into ``cache_dir/<name>-<hash[:12]>/`` and return that directory.

    Generation goes to a temporary sibling directory that is renamed into place when complete, so an
    interrupted run never leaves a half-written cache entry (and two concurrent runs both end up with one).
    """
    r = _resolved(spec)
    cache = Path(cache_dir)
    final = cache / f"{r['name']}-{scene_hash(r)[:12]}"
    if (final / "scene.json").is_file():
        return final
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-{uuid.uuid4().hex[:6]}-", dir=cache))
    os.chmod(tmp, 0o755)
    try:
        simulate_scene(r, tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if (final / "scene.json").is_file():  # another process won the race
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                shutil.rmtree(final, ignore_errors=True)  # a stale, incomplete directory: replace it
                os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final
