"""On-device camera images: a pure-JAX ray caster over the model's primitive geoms.

MuJoCo's batch renderer needs MuJoCo Warp and `mjx.ray` has no cylinders, so this module casts one ray per
pixel against every visible geom (rays x geoms, argmin over geoms; ../shared/MJX.md §2.5). It approximates
what dm_control's `physics.render` (MuJoCo's OpenGL renderer) shows for the URLB cameras:

* geoms: plane (finite extent from its size), sphere, capsule, ellipsoid, box, cylinder; a mesh is drawn as
  the convex hull of (at most HULL_VERTICES of) its vertices (jaco's links and fingers).
  Only geoms of groups 0-2 (dm_control's default) with alpha > 0 are drawn.
* colour: material rgba (via geom_matid) or geom rgba; a textured plane gets a procedural, box-filtered
  checker whose two colours are read from the model's 2D texture (dm_control's `grid`).
* lights: the headlight (ambient + diffuse + specular along the view direction) and the model's lights
  (spot / directional, poses from `data` by their tracking mode), Blinn-Phong with the material's specular
  and shininess, like OpenGL's fixed pipeline.
* optional hard shadows (one shadow ray per pixel towards each shadow-casting light) and optional planar
  reflections (one mirrored ray per reflective-plane pixel, blended by the material's reflectance).
* background: the skybox texture reduced to a lookup table over the ray's elevation (the random star marks
  are dropped).

Camera pose comes from `data.cam_xpos` / `data.cam_xmat` (MJX's kinematics computes them, so trackcom cameras
follow the body); lights are posed from `data.xpos` / `xmat` / `subtree_com`. See docs/RENDERING.md.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

Array = jax.Array

PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH = (
    int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID), int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_MESH),
)
SUPPORTED = (PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH)
HULL_VERTICES = 48  # a mesh is drawn as the convex hull of this many of its hull's vertices (see hull_planes)
_EPS = 1e-4
_INF = 1e10
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)


# --------------------------------------------------------------------------- ray-primitive intersection
# All take ray origins o and directions d in the geom's frame ([..., G, 3]) and sizes [G, 3]; they return the
# nearest hit distance t > _EPS along d ([..., G]), or _INF.

def _valid(t, ok):
    return jnp.where(ok & (t > _EPS), t, _INF)


def _sphere_t(o, d, r):
    b = jnp.sum(o * d, -1)
    c = jnp.sum(o * o, -1) - r * r
    disc = b * b - c
    return _valid(-b - jnp.sqrt(jnp.maximum(disc, 0.0)), disc >= 0)


def _ellipsoid_t(o, d, s):
    o, d = o / s, d / s
    a = jnp.sum(d * d, -1)
    b = jnp.sum(o * d, -1)
    c = jnp.sum(o * o, -1) - 1.0
    disc = b * b - a * c
    return _valid((-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / a, disc >= 0)


def _side_t(o, d, r, h):
    """The lateral surface |z| <= h of a z-axis cylinder of radius r."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r * r
    disc = b * b - a * c
    t = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.maximum(a, 1e-12)
    z = o[..., 2] + t * d[..., 2]
    return _valid(t, (disc >= 0) & (a > 1e-12) & (jnp.abs(z) <= h))


def _capsule_t(o, d, s):
    r, h = s[:, 0], s[:, 1]
    top = o - jnp.stack([0 * h, 0 * h, h], -1)
    bot = o + jnp.stack([0 * h, 0 * h, h], -1)
    return jnp.minimum(_side_t(o, d, r, h), jnp.minimum(_sphere_t(top, d, r), _sphere_t(bot, d, r)))


def _cylinder_t(o, d, s):
    r, h = s[:, 0], s[:, 1]
    dz = jnp.where(jnp.abs(d[..., 2]) < 1e-12, 1e-12, d[..., 2])
    caps = []
    for sign in (1.0, -1.0):
        t = (sign * h - o[..., 2]) / dz
        x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
        caps.append(_valid(t, x * x + y * y <= r * r))
    return jnp.minimum(_side_t(o, d, r, h), jnp.minimum(*caps))


def _box_t(o, d, s):
    inv = 1.0 / jnp.where(jnp.abs(d) < 1e-12, 1e-12, d)
    t1, t2 = (-s - o) * inv, (s - o) * inv
    tmin = jnp.max(jnp.minimum(t1, t2), -1)
    tmax = jnp.min(jnp.maximum(t1, t2), -1)
    return _valid(tmin, tmax >= tmin)


def _plane_t(o, d, s):
    dz = jnp.where(jnp.abs(d[..., 2]) < 1e-12, -1e-12, d[..., 2])
    t = -o[..., 2] / dz
    x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
    inside = ((s[:, 0] <= 0) | (jnp.abs(x) <= s[:, 0])) & ((s[:, 1] <= 0) | (jnp.abs(y) <= s[:, 1]))
    return _valid(t, (o[..., 2] > 0) & (d[..., 2] < 0) & inside)  # one-sided, like MuJoCo's planes


def _hull_t(o, d, planes, faces_per_step: int = 23):
    """Convex polytope {x: n.x + e <= 0 for every face} (planes [G, F, 4] = (n, e); padding faces n = 0,
    e = -1 constrain nothing): the ray's entry distance (Kay-Kajiya slabs over the faces).

    Memory: all faces at once makes [R, G, F] intermediates (jaco: 7056 x 14 x 92 floats per image), which ran
    the GPU out of memory from 512 images on; a scan over blocks of `faces_per_step` faces keeps running
    entry/exit distances [R, G] and [R, G, faces_per_step] temporaries. The dot products over xyz are written
    out elementwise so that XLA fuses each block into its reductions."""
    G, F = planes.shape[:2]
    k = min(faces_per_step, F)
    pad = -F % k  # padding faces constrain nothing
    planes = jnp.concatenate([planes, jnp.broadcast_to(jnp.asarray([0.0, 0, 0, -1]), (G, pad, 4))], 1)
    blocks = jnp.moveaxis(planes.reshape(G, -1, k, 4), 1, 0)  # [F/k, G, k, 4]

    def block(carry, p):
        t_in, t_out, outside = carry
        n, e = p[..., :3], p[..., 3]

        def dot(v):  # v [R|1, G, 3] -> [R|1, G, k]
            return sum(v[..., :, None, j] * n[..., j] for j in range(3))

        s, den = dot(o) + e, dot(d)
        par = jnp.abs(den) < 1e-12
        t = -s / jnp.where(par, 1.0, den)
        t_in = jnp.maximum(t_in, jnp.max(jnp.where(~par & (den < 0), t, -_INF), -1))
        t_out = jnp.minimum(t_out, jnp.min(jnp.where(~par & (den > 0), t, _INF), -1))
        return (t_in, t_out, outside | jnp.any(par & (s > 0), -1)), None

    shape = d.shape[:-1]  # [R, G]
    init = (jnp.full(shape, -_INF), jnp.full(shape, _INF), jnp.zeros(shape, bool))
    (t_in, t_out, outside), _ = jax.lax.scan(block, init, blocks)
    return _valid(t_in, (t_in <= t_out) & ~outside)


def hull_planes(vertices: np.ndarray, max_vertices: int = HULL_VERTICES) -> np.ndarray:
    """Face planes [F, 4] (outward unit normal, offset) of the convex hull of `vertices` [N, 3], reduced to
    at most `max_vertices` hull vertices by farthest-point sampling (an inscribed hull: the silhouette shrinks
    by at most the sampling gap). Stands in for mesh geoms, which the caster cannot draw exactly."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(vertices, np.float64)
    pts = pts[ConvexHull(pts).vertices]
    if len(pts) > max_vertices:
        chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
        dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
        while len(chosen) < max_vertices:
            chosen.append(int(np.argmax(dist)))
            dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
        pts = pts[chosen]
    return ConvexHull(pts).equations.astype(np.float32)  # n.x + e <= 0 inside


_INTERSECT = {PLANE: _plane_t, SPHERE: lambda o, d, s: _sphere_t(o, d, s[:, 0]), CAPSULE: _capsule_t,
              ELLIPSOID: _ellipsoid_t, CYLINDER: _cylinder_t, BOX: _box_t, MESH: _hull_t}


def _local_normal(gtype, p, s, planes):
    """Outward normal at a local hit point p [R, 3] of geoms with types gtype [R], sizes s [R, 3] and hull
    planes [R, F, 4] (meshes: the face the point lies on)."""
    z = jnp.zeros_like(p[..., 0])
    n_plane = jnp.stack([z, z, z + 1.0], -1)
    n_ellipsoid = p / jnp.maximum(s, 1e-9) ** 2
    axis = jnp.stack([z, z, jnp.clip(p[..., 2], -s[..., 1], s[..., 1])], -1)
    n_capsule = p - axis
    radial = jnp.stack([p[..., 0], p[..., 1], z], -1)
    on_cap = jnp.abs(p[..., 2]) >= s[..., 1] - 1e-4 * (1.0 + s[..., 1])
    n_cylinder = jnp.where(on_cap[..., None], jnp.stack([z, z, jnp.sign(p[..., 2])], -1), radial)
    q = jnp.abs(p) / jnp.maximum(s, 1e-9)
    n_box = jax.nn.one_hot(jnp.argmax(q, -1), 3) * jnp.sign(p)
    face = jnp.argmax(jnp.einsum("rj,rfj->rf", p, planes[..., :3]) + planes[..., 3], -1)
    n_hull = jnp.take_along_axis(planes[..., :3], face[:, None, None], 1)[:, 0]
    n = jnp.select(
        [gtype[..., None] == t for t in (PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, MESH)],
        [n_plane, p, n_capsule, n_ellipsoid, n_cylinder, n_hull],
        n_box,
    )
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


# --------------------------------------------------------------------------- static scene description
@dataclasses.dataclass(frozen=True)
class _Scene:
    geoms: np.ndarray  # [G] visible geom ids, grouped by type
    groups: tuple  # ((type, start, stop), ...) slices of `geoms`
    types: np.ndarray  # [G]
    rgb: np.ndarray  # [G, 3] base colour
    specular: np.ndarray  # [G]
    shininess: np.ndarray  # [G] OpenGL exponent
    reflectance: np.ndarray  # [G]
    checker: np.ndarray  # [G, 2, 3] checker colours (textured planes), else the base colour twice
    tex_scale: np.ndarray  # [G, 2] local xy -> texture uv
    textured: np.ndarray  # [G] bool
    casters: np.ndarray  # [G] bool: casts shadows / shows in reflections (non-plane)
    bodyid: np.ndarray  # [G]
    planes: np.ndarray  # [G, F, 4] hull face planes of mesh geoms (padding elsewhere)


def _checker_colours(m: mujoco.MjModel, tex: int) -> np.ndarray:
    w, h, c = int(m.tex_width[tex]), int(m.tex_height[tex]), int(m.tex_nchannel[tex])
    data = np.asarray(m.tex_data[m.tex_adr[tex]:m.tex_adr[tex] + w * h * c]).reshape(h, w, c)[..., :3]
    # a builtin checker is 2x2 squares: sample the middle of two diagonal-neighbour squares
    return np.stack([data[h // 4, w // 4], data[h // 4, 3 * w // 4]]).astype(np.float32) / 255.0


def _scene(m: mujoco.MjModel, groups: tuple[int, ...]) -> _Scene:
    keep = [
        g for g in range(m.ngeom)
        if m.geom_type[g] in SUPPORTED and m.geom_group[g] in groups and m.geom_rgba[g, 3] > 0
    ]
    keep = sorted(keep, key=lambda g: (SUPPORTED.index(int(m.geom_type[g])), g))
    geoms = np.asarray(keep, np.int32)
    spans, start = [], 0
    for t in SUPPORTED:
        n = int(np.sum(m.geom_type[geoms] == t))
        if n:
            spans.append((t, start, start + n))
            start += n
    rgb, spec, shin, refl, checker, scale, textured = [], [], [], [], [], [], []
    for g in geoms:
        mat = int(m.geom_matid[g])
        rgba = np.asarray(m.geom_rgba[g], np.float32)
        if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
            rgba = np.asarray(m.mat_rgba[mat], np.float32)
        rgb.append(rgba[:3])
        spec.append(m.mat_specular[mat] if mat >= 0 else 0.5)
        shin.append(128.0 * (m.mat_shininess[mat] if mat >= 0 else 0.5))
        refl.append(m.mat_reflectance[mat] if mat >= 0 and m.geom_type[g] == PLANE else 0.0)
        tex = int(m.mat_texid[mat, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)]) if mat >= 0 else -1
        is_tex = tex >= 0 and m.geom_type[g] == PLANE and m.tex_type[tex] == int(mujoco.mjtTexture.mjTEXTURE_2D)
        textured.append(is_tex)
        checker.append(_checker_colours(m, tex) * rgba[:3] if is_tex else np.stack([rgba[:3]] * 2))
        if is_tex:
            rep = np.asarray(m.mat_texrepeat[mat], np.float32)
            size = np.asarray(m.geom_size[g, :2], np.float32)
            # texuniform: texrepeat repetitions per unit length; else texrepeat over the plane's extent
            scale.append(rep if m.mat_texuniform[mat] else rep / np.maximum(2 * size, 1e-9))
        else:
            scale.append(np.ones(2, np.float32))
    types = m.geom_type[geoms].astype(np.int32)
    hulls = {int(g): hull_planes(_mesh_vertices(m, int(m.geom_dataid[g]))) for g in geoms if m.geom_type[g] == MESH}
    n_faces = max([len(h) for h in hulls.values()], default=1)
    planes = np.tile(np.asarray([0, 0, 0, -1], np.float32), (len(geoms), n_faces, 1))  # padding: no constraint
    for i, g in enumerate(geoms):
        if int(g) in hulls:
            planes[i, :len(hulls[int(g)])] = hulls[int(g)]
    return _Scene(
        geoms=geoms, groups=tuple(spans), types=types, rgb=np.asarray(rgb, np.float32),
        specular=np.asarray(spec, np.float32), shininess=np.asarray(shin, np.float32),
        reflectance=np.asarray(refl, np.float32), checker=np.asarray(checker, np.float32),
        tex_scale=np.asarray(scale, np.float32), textured=np.asarray(textured, bool),
        casters=types != PLANE, bodyid=m.geom_bodyid[geoms].astype(np.int32), planes=planes,
    )


def _mesh_vertices(m: mujoco.MjModel, mesh: int) -> np.ndarray:
    """A mesh's vertices [N, 3] in its geom's frame (MuJoCo stores them so after compiling)."""
    start, n = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
    return np.asarray(m.mesh_vert[start:start + n])


def _sky_table(m: mujoco.MjModel, n: int = 65) -> np.ndarray:
    """[n, 3] skybox colour as a function of the ray's sin(elevation) in [-1, 1]."""
    sky = [t for t in range(m.ntex) if m.tex_type[t] == int(mujoco.mjtTexture.mjTEXTURE_SKYBOX)]
    if not sky:
        return np.tile(np.asarray(m.vis.rgba.fog[:3], np.float32), (n, 1))
    t = sky[0]
    w, c = int(m.tex_width[t]), int(m.tex_nchannel[t])
    faces = np.asarray(m.tex_data[m.tex_adr[t]:m.tex_adr[t] + 6 * w * w * c]).reshape(6, w, w, c)[..., :3]
    out = []
    for s in np.linspace(-1, 1, n):
        el = np.arcsin(s)
        if abs(el) <= np.pi / 4:  # side face (+x), centre column; row 0 is the top edge
            row = (1 - np.tan(el)) / 2 * (w - 1)
            out.append(faces[0, int(round(row)), w // 2])
        else:  # top (+z, face 2) or bottom (face 3): distance from the face centre
            off = abs(1 / np.tan(el)) * (w - 1) / 2
            out.append(faces[2 if el > 0 else 3, int(round((w - 1) / 2 + off)), w // 2])
    return np.asarray(out, np.float32) / 255.0


@dataclasses.dataclass(frozen=True)
class _Light:
    body: int
    mode: int
    pos: np.ndarray  # local pos (fixed), pos0 (track) or poscom0 (trackcom)
    dir: np.ndarray
    spot: bool
    cos_cutoff: float
    exponent: float
    ambient: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray
    shadow: bool


def _lights(m: mujoco.MjModel) -> tuple[_Light, ...]:
    out = []
    for i in range(m.nlight):
        if not m.light_active[i]:
            continue
        mode = int(m.light_mode[i])
        pos = {int(mujoco.mjtCamLight.mjCAMLIGHT_TRACK): m.light_pos0[i],
               int(mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM): m.light_poscom0[i]}.get(mode, m.light_pos[i])
        out.append(_Light(
            body=int(m.light_bodyid[i]), mode=mode, pos=np.asarray(pos, np.float32),
            dir=np.asarray(m.light_dir0[i] if mode in (1, 2) else m.light_dir[i], np.float32),
            spot=int(m.light_type[i]) == int(mujoco.mjtLightType.mjLIGHT_SPOT),
            cos_cutoff=float(np.cos(np.deg2rad(m.light_cutoff[i]))), exponent=float(m.light_exponent[i]),
            ambient=np.asarray(m.light_ambient[i], np.float32), diffuse=np.asarray(m.light_diffuse[i], np.float32),
            specular=np.asarray(m.light_specular[i], np.float32), shadow=bool(m.light_castshadow[i]),
        ))
    return tuple(out)


def _light_pose(light: _Light, d: mjx.Data):
    b = light.body
    if light.mode == int(mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM):
        return d.subtree_com[b] + light.pos, jnp.asarray(light.dir)
    if light.mode == int(mujoco.mjtCamLight.mjCAMLIGHT_TRACK):
        return d.xpos[b] + light.pos, jnp.asarray(light.dir)
    return d.xpos[b] + d.xmat[b] @ light.pos, d.xmat[b] @ light.dir  # fixed (other modes approximated so)


# --------------------------------------------------------------------------- the renderer
class Renderer:
    """`render(mjx_model, data) -> uint8 [H, W, 3]` for one camera; pure, jit- and vmap-able.

    `render.with_segmentation(m, d)` also returns the geom id per pixel ([H, W] int32, -1 = background).
    """

    def __init__(self, mj_model: mujoco.MjModel, camera: str | int, height: int = 84, width: int = 84, *,
                 shadows: bool = True, reflections: bool = False, groups: tuple[int, ...] = (0, 1, 2)):
        if isinstance(camera, str):
            cam = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam < 0:
                raise ValueError(f"no camera {camera!r} in the model")
        else:
            cam = int(camera)
            if not 0 <= cam < mj_model.ncam:
                raise ValueError(f"camera id {cam} out of range [0, {mj_model.ncam})")
        self.camera, self.height, self.width = cam, height, width
        self.shadows, self.reflections = shadows, reflections
        self.scene = _scene(mj_model, groups)
        self.lights = _lights(mj_model)
        self.sky = _sky_table(mj_model)
        hl = mj_model.vis.headlight
        self.headlight = (bool(hl.active), np.asarray(hl.ambient, np.float32),
                          np.asarray(hl.diffuse, np.float32), np.asarray(hl.specular, np.float32))
        # pixel grid in camera coordinates (x right, y up, looking along -z); row 0 is the top
        tan = np.tan(np.deg2rad(mj_model.cam_fovy[cam]) / 2)
        u = (2 * (np.arange(width) + 0.5) / width - 1) * tan * width / height
        v = (1 - 2 * (np.arange(height) + 0.5) / height) * tan
        uu, vv = np.meshgrid(u, v)
        self._pix = np.stack([uu, vv, -np.ones_like(uu)], -1).reshape(-1, 3).astype(np.float32)  # [R, 3]
        self._pixel_angle = float(2 * tan / height)  # radians per pixel, for texture filtering

    # ---------------------------------------------------------------- ray casting
    def _cast(self, m, d, o, dirs, mask=None):
        """Nearest hit of rays (o [R, 3] or [3], dirs [R, 3]) over the scene's geoms -> (t [R], index [R])."""
        sc = self.scene
        gid = jnp.asarray(sc.geoms)
        pos, mat, size = d.geom_xpos[gid], d.geom_xmat[gid], m.geom_size[gid]
        ts = []
        for gtype, a, b in sc.groups:
            rel = o[..., None, :] - pos[a:b]  # [R|1, g, 3]
            o_l = jnp.einsum("...gi,gij->...gj", rel, mat[a:b])
            d_l = jnp.einsum("ri,gij->rgj", dirs, mat[a:b])
            arg = jnp.asarray(sc.planes[a:b]) if gtype == MESH else size[a:b]
            ts.append(_INTERSECT[gtype](o_l, d_l, arg))
        t = jnp.concatenate([jnp.broadcast_to(x, (dirs.shape[0], x.shape[-1])) for x in ts], -1)  # [R, G]
        if mask is not None:
            t = jnp.where(jnp.asarray(mask), t, _INF)
        idx = jnp.argmin(t, -1)
        return jnp.take_along_axis(t, idx[:, None], -1)[:, 0], idx

    def _any_hit(self, m, d, o, dirs, tmax, mask):
        t, _ = self._cast(m, d, o, dirs, mask)
        return t < tmax

    # ---------------------------------------------------------------- shading
    def _shade(self, m, d, p, n, view, idx, cam_fwd, dist, shadow):
        """Colour [R, 3] of hits at p with normals n (view = ray direction)."""
        sc = self.scene
        # base colour; textured planes: box-filtered checker (uv footprint from the pixel's cone)
        gid = jnp.asarray(sc.geoms)[idx]
        p_l = jnp.einsum("ri,rij->rj", p - d.geom_xpos[gid], d.geom_xmat[gid])
        # texture space starts at the plane's (-x, +y) corner with v pointing to -y (fitted to MuJoCo's
        # images; one checker square per 1 / texrepeat)
        half = m.geom_size[gid][:, :2]
        uv = jnp.stack([p_l[:, 0] + half[:, 0], half[:, 1] - p_l[:, 1]], -1) * jnp.asarray(sc.tex_scale)[idx]
        cos_in = jnp.maximum(jnp.abs(jnp.sum(n * view, -1)), 0.05)
        w = (dist * self._pixel_angle / cos_in)[:, None] * jnp.asarray(sc.tex_scale)[idx] + 1e-4

        def tri(x):  # integral of the square wave
            h = x / 2.0
            return jnp.floor(h) + 2.0 * jnp.maximum(h - jnp.floor(h) - 0.5, 0.0)

        frac = (tri(uv + w / 2) - tri(uv - w / 2)) / w  # fraction of "odd" cells along each axis
        odd = frac[:, 0] * (1 - frac[:, 1]) + frac[:, 1] * (1 - frac[:, 0])
        checker = jnp.asarray(sc.checker)[idx]  # [R, 2, 3]
        base = checker[:, 0] * (1 - odd[:, None]) + checker[:, 1] * odd[:, None]
        base = jnp.where(jnp.asarray(sc.textured)[idx][:, None], base, jnp.asarray(sc.rgb)[idx])

        spec_k = jnp.asarray(sc.specular)[idx][:, None]
        shin = jnp.asarray(sc.shininess)[idx][:, None]
        V = -view
        ambient = jnp.zeros_like(base)
        diffuse = jnp.zeros_like(base)
        specular = jnp.zeros_like(base)

        def add(L, amb, dif, spc, atten):
            ndl = jnp.sum(n * L, -1, keepdims=True)
            lit = (ndl > 0) * atten
            hv = L + V
            hv = hv / jnp.maximum(jnp.linalg.norm(hv, axis=-1, keepdims=True), 1e-9)
            ndh = jnp.maximum(jnp.sum(n * hv, -1, keepdims=True), 0.0)
            return amb * atten, dif * jnp.maximum(ndl, 0) * atten, spc * lit * ndh ** shin

        active, h_amb, h_dif, h_spc = self.headlight
        if active:
            L = jnp.broadcast_to(-cam_fwd, p.shape)
            a, df, s = add(L, h_amb, h_dif, h_spc, jnp.ones_like(p[:, :1]))
            ambient, diffuse, specular = ambient + a, diffuse + df, specular + s
        for light in self.lights:
            lpos, ldir = _light_pose(light, d)
            if light.spot:
                to_l = lpos - p
                dl = jnp.linalg.norm(to_l, axis=-1, keepdims=True)
                L = to_l / jnp.maximum(dl, 1e-9)
                c = jnp.sum(-L * ldir, -1, keepdims=True)
                atten = jnp.where(c >= light.cos_cutoff, jnp.maximum(c, 0) ** light.exponent, 0.0)
            else:
                L = jnp.broadcast_to(-ldir / jnp.linalg.norm(ldir), p.shape)
                dl = jnp.full_like(p[:, :1], _INF)
                atten = jnp.ones_like(p[:, :1])
            a, df, s = add(L, light.ambient, light.diffuse, light.specular, atten)
            if shadow and light.shadow:
                blocked = self._any_hit(m, d, p + n * 1e-3, L, dl[:, 0], self.scene.casters)
                df, s = df * ~blocked[:, None], s * ~blocked[:, None]
            ambient, diffuse, specular = ambient + a, diffuse + df, specular + s
        return jnp.clip(base * (ambient + diffuse) + spec_k * specular, 0.0, 1.0)

    def _background(self, dirs):
        s = jnp.clip(dirs[:, 2] / jnp.linalg.norm(dirs, axis=-1), -1, 1)
        x = (s + 1) / 2 * (self.sky.shape[0] - 1)
        i0 = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, self.sky.shape[0] - 2)
        f = (x - i0)[:, None]
        sky = jnp.asarray(self.sky)
        return sky[i0] * (1 - f) + sky[i0 + 1] * f

    def with_segmentation(self, m: mjx.Model, d: mjx.Data) -> tuple[Array, Array]:
        """(rgb uint8 [H, W, 3], geom id int32 [H, W] with -1 for background)."""
        sc = self.scene
        origin = d.cam_xpos[self.camera]
        cam_mat = d.cam_xmat[self.camera].reshape(3, 3)
        dirs = jnp.asarray(self._pix) @ cam_mat.T
        dirs = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)  # [R, 3]
        t, idx = self._cast(m, d, origin, dirs)
        hit = t < _INF / 2
        t = jnp.where(hit, t, 1.0)
        p = origin + t[:, None] * dirs
        gid = jnp.asarray(sc.geoms)[idx]
        p_l = jnp.einsum("ri,rij->rj", p - d.geom_xpos[gid], d.geom_xmat[gid])
        n = jnp.einsum("rij,rj->ri", d.geom_xmat[gid], _local_normal(
            jnp.asarray(sc.types)[idx], p_l, m.geom_size[gid], jnp.asarray(sc.planes)[idx]))
        cam_fwd = -cam_mat[:, 2]
        colour = self._shade(m, d, p, n, dirs, idx, cam_fwd, t, self.shadows)
        if self.reflections and np.any(sc.reflectance > 0):
            rho = jnp.asarray(sc.reflectance)[idx][:, None] * hit[:, None]
            rdir = dirs - 2 * jnp.sum(dirs * n, -1, keepdims=True) * n
            ro = p + n * 1e-3
            rt, ridx = self._cast(m, d, ro, rdir, sc.casters)
            rhit = (rt < _INF / 2) & (rho[:, 0] > 0)
            rt = jnp.where(rhit, rt, 1.0)
            rp = ro + rt[:, None] * rdir
            rg = jnp.asarray(sc.geoms)[ridx]
            rp_l = jnp.einsum("ri,rij->rj", rp - d.geom_xpos[rg], d.geom_xmat[rg])
            rn = jnp.einsum("rij,rj->ri", d.geom_xmat[rg],
                            _local_normal(jnp.asarray(sc.types)[ridx], rp_l, m.geom_size[rg],
                                          jnp.asarray(sc.planes)[ridx]))
            rcol = self._shade(m, d, rp, rn, rdir, ridx, cam_fwd, t + rt, False)
            # where a mirrored geom shows, blend it in by the reflectance (measured: the floor elsewhere keeps
            # its full colour in MuJoCo's image)
            colour = jnp.where(rhit[:, None], colour * (1 - rho) + rho * rcol, colour)
        colour = jnp.where(hit[:, None], colour, self._background(dirs))
        rgb = jnp.round(colour * 255.0).astype(jnp.uint8).reshape(self.height, self.width, 3)
        seg = jnp.where(hit, gid, -1).astype(jnp.int32).reshape(self.height, self.width)
        return rgb, seg

    def __call__(self, m: mjx.Model, d: mjx.Data) -> Array:
        return self.with_segmentation(m, d)[0]


def make_renderer(mj_model: mujoco.MjModel, camera: str | int, height: int = 84, width: int = 84,
                  **options) -> Renderer:
    """A renderer for one camera: `render(mjx_model, data) -> uint8 [H, W, 3]` (see `Renderer`)."""
    return Renderer(mj_model, camera, height, width, **options)
