"""Offscreen OpenGL renderer (moderngl on EGL; Mesa's llvmpipe on a CPU-only machine).

Per image: a shadow map from the sun, then one multisampled pass that draws the
Earth (an analytic sphere, ray-traced per pixel) and the spacecraft (Blinn-Phong
foil, cells and rods with the shadow map and an Earth-albedo term). The pass
writes linear radiance, spacecraft coverage and camera depth; the camera effects
and the 8-bit conversion follow in numpy/OpenCV.

The projection reproduces OpenCV's pinhole exactly: clip coordinates are built
from (fx, fy, cx, cy) so that a camera-frame point lands on pixel
``(fx X/Z + cx, fy Y/Z + cy)`` with pixel centres at integers, and image row v
is framebuffer row v (no flip). A camera with distortion is rendered as a slightly
larger pinhole image and remapped with ``cv2.remap`` through the exact inverse
of the distortion, so that rendered points land where ``project_points`` puts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satpose.geometry import Camera, backproject, matrix_from_quat, project_points
from satpose.render.mesh import Mesh, tango_mesh
from satpose.render.scene import EARTH_RADIUS_KM, SceneParams
from satpose.tango import BOUNDING_RADIUS

NEAR, FAR = 0.05, 200.0  # metres
BACKGROUND_DEPTH = 1.0e4  # depth written where no spacecraft is
SHADOW_SIZE = 2048
MIN_ROD_PX = 0.6  # rods are drawn at least this radius (pixels), dimmed to match
SAMPLES = 4  # MSAA samples; a mask pixel is one that at least one sample covers

#: Value noise shared by the spacecraft and Earth shaders.
_NOISE_GLSL = """
float hash(vec3 p) {
    p = fract(p * 0.3183099 + vec3(0.1, 0.2, 0.3));
    p *= 17.0;
    return fract(p.x * p.y * p.z * (p.x + p.y + p.z));
}
float vnoise(vec3 x) {
    vec3 i = floor(x);
    vec3 f = fract(x);
    f = f * f * (3.0 - 2.0 * f);
    return mix(mix(mix(hash(i + vec3(0, 0, 0)), hash(i + vec3(1, 0, 0)), f.x),
                   mix(hash(i + vec3(0, 1, 0)), hash(i + vec3(1, 1, 0)), f.x), f.y),
               mix(mix(hash(i + vec3(0, 0, 1)), hash(i + vec3(1, 0, 1)), f.x),
                   mix(hash(i + vec3(0, 1, 1)), hash(i + vec3(1, 1, 1)), f.x), f.y), f.z);
}
""".strip("\n")

_VERT = """
#version 330
uniform mat3 R;
uniform vec3 t;
uniform vec4 K;      // fx, fy, cx, cy
uniform vec2 size;   // W, H
uniform vec2 depth_ab;
in vec3 in_pos;
in vec3 in_normal;
in float in_mat;
in vec3 in_anchor;
uniform float min_rod_px;
out vec3 v_cam;
out vec3 v_normal;
out vec3 v_body;
out float v_thin;
flat out int v_mat;
void main() {
    vec3 p = R * in_pos + t;
    v_thin = 1.0;
    if (int(in_mat + 0.5) == 2) {
        // A rod thinner than min_rod_px (radius, pixels) is widened to it about its
        // axis and dimmed in proportion, so that it keeps its brightness on average
        // and always reaches the mask.
        vec3 a = R * in_anchor + t;
        vec3 off = p - a;
        float len = length(off);
        float minr = min_rod_px * a.z / K.x;
        if (len > 0.0 && len < minr) {
            p = a + off * (minr / len);
            v_thin = len / minr;
        }
    }
    v_cam = p;
    v_normal = R * in_normal;
    v_body = in_pos;
    v_mat = int(in_mat + 0.5);
    // OpenCV pinhole to clip space: pixel centre u maps to window x = u + 0.5.
    gl_Position = vec4((2.0 * K.x * p.x + (2.0 * K.z + 1.0 - size.x) * p.z) / size.x,
                       (2.0 * K.y * p.y + (2.0 * K.w + 1.0 - size.y) * p.z) / size.y,
                       depth_ab.x * p.z + depth_ab.y,
                       p.z);
}
"""

_SHADOW_VERT = """
#version 330
uniform mat3 R;
uniform vec3 t;
uniform mat3 L;      // rows: light x, light y, towards the sun (camera frame)
uniform vec3 centre;
uniform float extent;
in vec3 in_pos;
in vec3 in_normal;
in float in_mat;
void main() {
    vec3 q = L * (R * in_pos + t - centre) / extent;
    gl_Position = vec4(q.x, q.y, -q.z, 1.0);
}
"""

_SHADOW_FRAG = """
#version 330
void main() {}
"""

_FRAG = (
    """
#version 330
uniform vec3 sun;
uniform float sun_intensity;
uniform vec3 earth_dir;
uniform float ambient;
uniform mat3 L;
uniform vec3 centre;
uniform float extent;
uniform sampler2D shadow_map;
uniform float shadow_texel;
// material table: albedo, specular, shininess per material id
uniform vec3 mat_mli;
uniform vec3 mat_solar;
uniform vec3 mat_rod;
uniform vec3 mat_struct;
uniform float crinkle;
in vec3 v_cam;
in vec3 v_normal;
in vec3 v_body;
in float v_thin;
flat in int v_mat;
out vec4 frag;

"""
    + _NOISE_GLSL
    + """
float lit_fraction(vec3 p, vec3 n) {
    vec3 q = L * (p - centre) / extent;
    vec2 uv = q.xy * 0.5 + 0.5;
    float d = (-q.z) * 0.5 + 0.5;
    float bias = 0.002 + 0.004 * (1.0 - clamp(dot(n, sun), 0.0, 1.0));
    float s = 0.0;
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 2; j++) {
            vec2 o = (vec2(i, j) - 0.5) * shadow_texel;
            s += (d - bias <= texture(shadow_map, uv + o).r) ? 1.0 : 0.0;
        }
    }
    return s * 0.25;
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_cam);
    if (dot(n, view) < 0.0) n = -n;
    vec3 m = mat_struct;
    if (v_mat == 0) {
        m = mat_mli;
        // Crinkled multi-layer insulation: wrinkles tilt the normal in patches.
        vec3 w = vec3(vnoise(v_body * 9.0), vnoise(v_body * 9.0 + 7.1),
                      vnoise(v_body * 9.0 + 13.7)) - 0.5;
        w += 0.5 * (vec3(vnoise(v_body * 27.0 + 3.3), vnoise(v_body * 27.0 + 5.9),
                         vnoise(v_body * 27.0 + 11.1)) - 0.5);
        n = normalize(n + crinkle * w);
    } else if (v_mat == 1) {
        m = mat_solar;
        // Cell grid: thin bright gaps between 6 x 4 cm cells.
        vec2 cell = v_body.xy / vec2(0.06, 0.04);
        vec2 c = fract(cell);
        float gap = step(c.x, 0.06) + step(c.y, 0.08);
        m.x = mix(m.x, 0.2, clamp(gap, 0.0, 1.0));
        // Each cell sits a little tilted, so a sun glint lights some cells, not all.
        vec3 id = vec3(floor(cell), 0.5);
        n = normalize(n + 0.05 * (vec3(hash(id), hash(id + 3.1), hash(id + 5.3)) - 0.5));
    } else if (v_mat == 2) {
        m = mat_rod;
    }
    float ndl = dot(n, sun);
    float shadow = ndl > 0.0 ? lit_fraction(v_cam, normalize(v_normal)) : 0.0;
    vec3 h = normalize(sun + view);
    float spec = pow(max(dot(n, h), 0.0), m.z) * m.y;
    float diffuse = m.x * max(ndl, 0.0);
    float amb = ambient * m.x * (0.35 + 0.65 * max(dot(n, earth_dir), 0.0));
    float radiance = (sun_intensity * shadow * (diffuse + spec) + amb) * v_thin;
    frag = vec4(radiance, 1.0, v_cam.z, 0.0);
}
"""
)

_EARTH_VERT = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 0.0, 1.0); }
"""

_EARTH_FRAG = (
    """
#version 330
uniform vec4 K;            // fx, fy, cx, cy
uniform vec3 earth_centre; // camera frame, in Earth radii
uniform mat3 earth_rot;    // Earth-fixed to camera
uniform vec3 sun;
uniform float gain;
uniform float background;
out vec4 frag;

"""
    + _NOISE_GLSL
    + """
float fbm(vec3 p, int octaves) {
    float a = 0.5, s = 0.0;
    for (int i = 0; i < octaves; i++) {
        s += a * vnoise(p);
        p = p * 2.03 + vec3(1.7, 9.2, 4.1);
        a *= 0.5;
    }
    return s;
}
void main() {
    vec2 uv = gl_FragCoord.xy - 0.5;  // pixel centres at integers, row v = window y
    vec3 d = normalize(vec3((uv.x - K.z) / K.x, (uv.y - K.w) / K.y, 1.0));
    float b = dot(d, earth_centre);
    float c = dot(earth_centre, earth_centre) - 1.0;
    float disc = b * b - c;
    if (disc < 0.0 || b < 0.0) {
        // Miss: a thin bright limb of atmosphere just above the horizon.
        float miss = sqrt(max(c + 1.0 - b * b, 0.0)) - 1.0;  // height of closest approach
        float haze = exp(-max(miss, 0.0) / 0.008) * (b > 0.0 ? 1.0 : 0.0);
        vec3 pc = normalize(b * d - earth_centre);
        float lit = smoothstep(-0.15, 0.25, dot(pc, sun));
        frag = vec4(background + gain * 0.35 * haze * lit, 0.0, 0.0, 0.0);
        return;
    }
    float s = b - sqrt(disc);
    vec3 p = s * d - earth_centre;           // surface normal, camera frame
    vec3 e = transpose(earth_rot) * p;        // Earth-fixed
    // Procedural clouds over ocean and land (no Earth raster small enough ships
    // with a package): features from ~1000 km down to ~1 km on a 6371 km sphere.
    float land = smoothstep(0.50, 0.56, fbm(e * 2.5 + vec3(3.0), 6) + 0.08 * fbm(e * 90.0, 4));
    float big = fbm(e * 6.0 + vec3(11.0), 4);
    float fine = fbm(e * 70.0 + vec3(5.0), 5);
    float detail = fbm(e * 600.0 + vec3(2.0), 5);
    float cloud_base = 0.5 * big + 0.3 * fine + 0.2 * detail + 0.2 * big * fine;
    float bands = 0.5 + 0.5 * sin(asin(clamp(e.z, -1.0, 1.0)) * 7.0 + 4.0 * big);
    float cloud = smoothstep(0.47, 0.58, cloud_base + 0.10 * (bands - 0.5));
    cloud *= 0.45 + 0.55 * smoothstep(0.3, 0.7, 0.5 * fine + 0.5 * detail);
    float albedo = mix(mix(0.04, 0.13 + 0.1 * fine, land), 0.9, cloud);
    float mu = dot(p, sun);
    float day = smoothstep(-0.02, 0.12, mu) * (0.25 + 0.75 * clamp(mu, 0.0, 1.0));
    // Limb haze: the atmosphere brightens and flattens the disc near the horizon.
    float view_mu = clamp(-dot(d, p), 0.0, 1.0);
    float haze = pow(1.0 - view_mu, 4.0) * 0.5;
    float radiance = gain * (albedo * day * (1.0 - haze) + 0.4 * haze * smoothstep(-0.1, 0.3, mu));
    frag = vec4(background + radiance, 0.0, 0.0, 1.0);
}
"""
)


@dataclass
class RenderLayers:
    """The raw output of one render, before camera effects (all (H, W) float32
    except ``mask``): ``radiance`` linear [0, ~1+], ``coverage`` spacecraft share
    of each pixel, ``mask`` coverage > 0 as uint8 0/255, ``depth`` camera z of the
    spacecraft (``BACKGROUND_DEPTH`` elsewhere), ``earth`` Earth coverage."""

    radiance: np.ndarray
    coverage: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    earth: np.ndarray


def _write_mat3(uniform, M: np.ndarray) -> None:
    uniform.write(np.ascontiguousarray(np.asarray(M, dtype=np.float32).T).tobytes())


def _sun_frame(sun: np.ndarray) -> np.ndarray:
    """Rows: two axes orthogonal to ``sun``, then ``sun``."""
    s = sun / np.linalg.norm(sun)
    helper = np.array([1.0, 0.0, 0.0]) if abs(s[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, s)
    x /= np.linalg.norm(x)
    y = np.cross(s, x)
    return np.stack([x, y, s])


class Renderer:
    """Renders the Tango-like model through ``camera`` (scaled to ``size`` if given).

    One renderer holds one OpenGL context; make one per process (worker).
    ``render(q, r, scene)`` gives the final 8-bit image and mask; ``layers`` gives
    the linear layers before the camera effects.
    """

    def __init__(
        self, camera: Camera, size: tuple[int, int] | None = None, *, mesh: Mesh | None = None
    ):
        import moderngl

        if size is not None and tuple(size) != camera.size:
            camera = camera.scaled(*size)
        self.camera = camera
        self.mesh = mesh or tango_mesh()
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # moderngl raises plain Exception when EGL is missing
            from satpose.errors import SatposeError

            raise SatposeError(
                f"cannot create a headless OpenGL (EGL) context ({e}); install the system "
                "packages libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri (scripts/bootstrap.sh does)"
            ) from e
        self._pinhole, self._maps = self._plan(camera)
        w, h = self._pinhole.width, self._pinhole.height
        ctx = self.ctx
        self._prog = ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self._shadow_prog = ctx.program(vertex_shader=_SHADOW_VERT, fragment_shader=_SHADOW_FRAG)
        self._earth_prog = ctx.program(vertex_shader=_EARTH_VERT, fragment_shader=_EARTH_FRAG)
        vbo = ctx.buffer(self.mesh.interleaved().tobytes())
        fmt = (vbo, "3f 3f 1f 3f", "in_pos", "in_normal", "in_mat", "in_anchor")
        self._vao = ctx.vertex_array(self._prog, [fmt])
        self._shadow_vao = ctx.vertex_array(self._shadow_prog, [(vbo, "3f 28x", "in_pos")])
        tri = np.array([-1, -1, 3, -1, -1, 3], dtype=np.float32)
        self._earth_vao = ctx.vertex_array(
            self._earth_prog, [(ctx.buffer(tri.tobytes()), "2f", "in_xy")]
        )
        self._shadow_tex = ctx.depth_texture((SHADOW_SIZE, SHADOW_SIZE))
        self._shadow_tex.compare_func = ""
        self._shadow_tex.repeat_x = self._shadow_tex.repeat_y = False
        self._shadow_fbo = ctx.framebuffer(depth_attachment=self._shadow_tex)
        self._targets: dict[tuple[int, int], tuple] = {}
        # The background (Earth) is smooth: rendered at half resolution for large images.
        self._bg_scale = 2 if w >= 960 else 1
        bw, bh = -(-w // self._bg_scale), -(-h // self._bg_scale)
        self._bg_size = (bw, bh)
        self._bg_fbo = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer((bw, bh), 4, dtype="f4")]
        )
        lo = self.mesh.vertices.min(axis=0) - 0.02
        hi = self.mesh.vertices.max(axis=0) + 0.02
        self._box = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )

    def _target(self, w: int, h: int):
        """Cached multisampled + resolved framebuffers of at least ``w`` x ``h``
        (rounded up to 128 px, so that few sizes are ever made)."""
        key = (
            min(-(-w // 128) * 128, self._pinhole.width),
            min(-(-h // 128) * 128, self._pinhole.height),
        )
        if key not in self._targets:
            ctx = self.ctx
            msaa = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer(key, 4, samples=SAMPLES, dtype="f4")],
                depth_attachment=ctx.depth_renderbuffer(key, samples=SAMPLES),
            )
            single = ctx.framebuffer(color_attachments=[ctx.renderbuffer(key, 4, dtype="f4")])
            self._targets[key] = (msaa, single)
        return self._targets[key]

    def _crop(self, R: np.ndarray, t: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel window ``(x0, y0, x1, y1)`` (exclusive ends) of the pinhole image that
        holds the spacecraft, from its projected bounding box; None when out of view."""
        cam = self._pinhole
        p = self._box @ R.T + t
        if np.any(p[:, 2] <= NEAR):
            return (0, 0, cam.width, cam.height)
        u = cam.fx * p[:, 0] / p[:, 2] + cam.cx
        v = cam.fy * p[:, 1] / p[:, 2] + cam.cy
        x0, x1 = max(int(np.floor(u.min())) - 2, 0), min(int(np.ceil(u.max())) + 3, cam.width)
        y0, y1 = max(int(np.floor(v.min())) - 2, 0), min(int(np.ceil(v.max())) + 3, cam.height)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1

    # -- set-up -------------------------------------------------------------------------
    @staticmethod
    def _plan(camera: Camera) -> tuple[Camera, tuple[np.ndarray, np.ndarray] | None]:
        """The pinhole camera to rasterise with, and the remap from it to ``camera``.

        Without distortion the pinhole is the camera itself. With distortion it is a
        pinhole with the same focal lengths whose image covers the undistorted
        footprint of every output pixel; ``map_x, map_y`` hold, per output pixel,
        the pinhole pixel that sees the same ray (exact inverse of the distortion).
        """
        if not camera.has_distortion:
            return camera, None
        w, h = camera.width, camera.height
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        xy = backproject(np.stack([uu, vv], -1), np.ones((h, w)), camera)[..., :2]
        x0, y0 = xy[..., 0].min(), xy[..., 1].min()
        x1, y1 = xy[..., 0].max(), xy[..., 1].max()
        cx = -camera.fx * x0 + 2.0
        cy = -camera.fy * y0 + 2.0
        pw = int(np.ceil(camera.fx * (x1 - x0))) + 5
        ph = int(np.ceil(camera.fy * (y1 - y0))) + 5
        pinhole = Camera(camera.fx, camera.fy, float(cx), float(cy), pw, ph)
        map_x = (camera.fx * xy[..., 0] + cx).astype(np.float32)
        map_y = (camera.fy * xy[..., 1] + cy).astype(np.float32)
        return pinhole, (map_x, map_y)

    # -- rendering ----------------------------------------------------------------------
    def layers(self, q: np.ndarray, r: np.ndarray, scene: SceneParams) -> RenderLayers:
        """Linear layers of the pose ``(q, r)`` under ``scene``, in ``self.camera``."""
        import cv2
        import moderngl

        ctx = self.ctx
        cam = self._pinhole
        look = scene.look
        R = matrix_from_quat(np.asarray(q, dtype=np.float64))
        t = np.asarray(r, dtype=np.float64)
        sun = np.asarray(scene.sun, dtype=np.float64)
        sun = sun / np.linalg.norm(sun)
        L = _sun_frame(sun)
        centre = R @ np.array([0.0, 0.0, 0.16]) + t
        extent = 1.05 * BOUNDING_RADIUS

        for prog in (self._prog, self._shadow_prog):
            _write_mat3(prog["R"], R)
            prog["t"].value = tuple(t)
            _write_mat3(prog["L"], L)
            prog["centre"].value = tuple(centre)
            prog["extent"].value = extent

        ctx.disable(moderngl.CULL_FACE)
        W, H = cam.width, cam.height
        rad = np.full((H, W), look.background_level, dtype=np.float32)
        cov = np.zeros((H, W), dtype=np.float32)
        depth = np.full((H, W), BACKGROUND_DEPTH, dtype=np.float32)
        earth = np.zeros((H, W), dtype=np.float32)
        if scene.earth is not None:
            e = scene.earth
            ep = self._earth_prog
            s_ = self._bg_scale
            # exact pixel-centre mapping of a 1/s image: u' = (u + 0.5) / s - 0.5
            ep["K"].value = (
                cam.fx / s_,
                cam.fy / s_,
                (cam.cx + 0.5) / s_ - 0.5,
                (cam.cy + 0.5) / s_ - 0.5,
            )
            dist = (EARTH_RADIUS_KM + e.altitude_km) / EARTH_RADIUS_KM
            ep["earth_centre"].value = tuple(np.asarray(e.direction) * dist)
            _write_mat3(ep["earth_rot"], np.asarray(e.rotation).reshape(3, 3))
            ep["sun"].value = tuple(sun)
            ep["gain"].value = scene.sun_intensity
            ep["background"].value = look.background_level
            ctx.disable(moderngl.DEPTH_TEST)
            self._bg_fbo.use()
            self._bg_fbo.clear(0.0, 0.0, 0.0, 0.0)
            self._earth_vao.render(moderngl.TRIANGLES, vertices=3)
            bw, bh = self._bg_size
            bg = np.frombuffer(self._bg_fbo.read(components=4, dtype="f4"), dtype=np.float32)
            bg = bg.reshape(bh, bw, 4)[..., [0, 3]]
            if s_ != 1:
                # cv2.resize keeps the same pixel-centre convention
                bg = cv2.resize(bg, (bw * s_, bh * s_), interpolation=cv2.INTER_LINEAR)
            rad[:] = bg[:H, :W, 0]
            earth[:] = bg[:H, :W, 1]

        crop = self._crop(R, t)
        if crop is not None:
            x0, y0, x1, y1 = crop
            msaa, single = self._target(x1 - x0, y1 - y0)
            ctx.enable(moderngl.DEPTH_TEST)
            self._shadow_fbo.use()
            self._shadow_fbo.clear(depth=1.0)
            self._shadow_vao.render(moderngl.TRIANGLES)

            fw, fh = msaa.size
            p = self._prog
            p["K"].value = (cam.fx, cam.fy, cam.cx - x0, cam.cy - y0)
            p["size"].value = (float(fw), float(fh))
            p["depth_ab"].value = ((FAR + NEAR) / (FAR - NEAR), -2.0 * FAR * NEAR / (FAR - NEAR))
            p["sun"].value = tuple(sun)
            p["sun_intensity"].value = scene.sun_intensity
            ed = np.asarray(scene.earth_light_dir, dtype=np.float64)
            p["earth_dir"].value = tuple(ed / np.linalg.norm(ed))
            p["ambient"].value = scene.ambient
            p["shadow_texel"].value = 1.0 / SHADOW_SIZE
            p["mat_mli"].value = (look.mli_albedo, look.mli_specular, look.mli_shininess)
            p["mat_solar"].value = (look.solar_albedo, look.solar_specular, look.solar_shininess)
            p["mat_rod"].value = (look.rod_albedo, look.rod_specular, 30.0)
            p["mat_struct"].value = (look.structure_albedo, 0.3, 20.0)
            p["crinkle"].value = look.mli_crinkle
            p["min_rod_px"].value = MIN_ROD_PX
            p["shadow_map"].value = 0
            self._shadow_tex.use(location=0)
            msaa.use()
            msaa.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            self._vao.render(moderngl.TRIANGLES)
            ctx.copy_framebuffer(single, msaa)
            cw, ch = x1 - x0, y1 - y0
            sc = np.frombuffer(
                single.read(viewport=(0, 0, cw, ch), components=4, dtype="f4"), dtype=np.float32
            ).reshape(ch, cw, 4)
            # The spacecraft's radiance is coverage-weighted already (cleared to 0):
            # composite it over the background.
            c = sc[..., 1]
            rad[y0:y1, x0:x1] = rad[y0:y1, x0:x1] * (1.0 - c) + sc[..., 0]
            cov[y0:y1, x0:x1] = c
            # the depth channel is the coverage-weighted sum of the covered samples' z
            depth[y0:y1, x0:x1] = np.where(
                c > 0, sc[..., 2] / np.maximum(c, 1e-6), BACKGROUND_DEPTH
            )
            earth[y0:y1, x0:x1] *= 1.0 - c
        if self._maps is not None:
            mx, my = self._maps
            lin = cv2.remap(
                np.dstack([rad, cov, earth]),
                mx,
                my,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            rad, cov, earth = (np.ascontiguousarray(lin[..., i]) for i in range(3))
            depth = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        # A resolved pixel that one of the SAMPLES samples covers has coverage 1/SAMPLES.
        mask = ((cov >= 0.5 / SAMPLES) * 255).astype(np.uint8)
        if self._maps is not None:
            depth = np.where(mask > 0, depth, BACKGROUND_DEPTH).astype(np.float32)
        return RenderLayers(radiance=rad, coverage=cov, mask=mask, depth=depth, earth=earth)

    def render(
        self, q: np.ndarray, r: np.ndarray, scene: SceneParams | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The final 8-bit grayscale image and the 8-bit mask (0 / 255) of a pose
        (``scene`` defaults to a black sky with the sun behind the camera)."""
        from satpose.render.camera_effects import apply_camera_effects

        scene = SceneParams() if scene is None else scene

        lay = self.layers(q, r, scene)
        return apply_camera_effects(lay, scene, self.camera), lay.mask

    def release(self) -> None:
        """Free the OpenGL context."""
        self.ctx.release()


def keypoint_visibility(
    layers: RenderLayers, q: np.ndarray, r: np.ndarray, camera: Camera
) -> np.ndarray:
    """(11,) bools: keypoint in the image and not hidden by the spacecraft itself.

    A keypoint is hidden when every rendered surface in its 3x3 pixel neighbourhood
    is clearly nearer the camera than the keypoint (by 3 cm plus three pixel
    footprints); the neighbourhood keeps corners on the silhouette visible.
    """
    import cv2

    from satpose.geometry import transform_points
    from satpose.tango import KEYPOINTS

    p = transform_points(KEYPOINTS, q, r)
    uv = project_points(KEYPOINTS, q, r, camera)
    h, w = layers.depth.shape
    farthest = cv2.dilate(layers.depth, np.ones((3, 3), np.uint8))
    out = np.zeros(len(KEYPOINTS), dtype=bool)
    for k, ((u, v), z) in enumerate(zip(uv, p[:, 2], strict=True)):
        if not (np.isfinite(u) and -0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5 and z > 0):
            continue
        zb = farthest[int(round(v)), int(round(u))]
        out[k] = zb >= z - (0.03 + 3.0 * z / camera.fx)
    return out


__all__ = ["BACKGROUND_DEPTH", "RenderLayers", "Renderer", "keypoint_visibility"]
