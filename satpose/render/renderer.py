"""Offscreen OpenGL renderer (moderngl on EGL; Mesa's llvmpipe on a CPU-only machine).

Per image: the Earth (an analytic sphere, ray-traced per pixel at half resolution
for large images) when it is in view; then, in the window of pixels the spacecraft
covers only, a shadow map from the sun sized to the spacecraft's footprint and one
multisampled pass of the spacecraft (Blinn-Phong foil, cells and rods with the
shadow map and an Earth-albedo term) writing coverage-weighted radiance, coverage
and camera depth. The result is a compact :class:`RenderLayers`; the camera effects
and the 8-bit conversion follow in numpy/OpenCV.

The projection reproduces OpenCV's pinhole exactly: clip coordinates are built
from (fx, fy, cx, cy) so that a camera-frame point lands on pixel
``(fx X/Z + cx, fy Y/Z + cy)`` with pixel centres at integers, and image row v
is framebuffer row v (no flip). A camera with distortion is rendered as a slightly
larger pinhole image and remapped with ``cv2.remap`` through the exact inverse
of the distortion, so that rendered points land where ``project_points`` puts them.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from satpose.geometry import Camera, matrix_from_quat
from satpose.render import distortion, shaders, textures
from satpose.render.layers import BACKGROUND_DEPTH, SAMPLES, RenderLayers, keypoint_visibility
from satpose.render.mesh import Mesh, frame_points, mesh_bounds, tango_mesh
from satpose.render.scene import EARTH_RADIUS_KM, SceneParams
from satpose.tango import BOUNDING_RADIUS

NEAR, FAR = 0.05, 200.0  # metres
SHADOW_SIZE = 2048  # largest shadow map (texels a side)
MIN_SHADOW = 256
SHADOW_TEXELS_PER_PIXEL = 1.0  # shadow texels per image pixel across the spacecraft
MIN_ROD_PX = 0.6  # rods are drawn at least this radius (pixels), dimmed to match
_WINDOW_CACHE = 6  # multisampled framebuffers kept (one per rounded window side)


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


#: Tango's shadow volume: its centre (body frame) and radius.
TANGO_CENTRE = (0.0, 0.0, 0.16)


class Renderer:
    """Renders a spacecraft's ``mesh`` (default: the Tango-like model) through
    ``camera`` (scaled to ``size`` if given).

    ``centre`` (body frame, m) and ``bounding_radius`` (about ``centre``) bound the mesh
    for its shadow map; for a given mesh they default to its bounding box's centre and
    the radius about it, and the depth range scales with that radius. A mesh that is
    not ``closed`` is drawn double-sided (no back-face culling).
    One renderer holds one OpenGL context; make one per process (worker).
    ``render(q, r, scene)`` gives the final 8-bit image and mask; ``layers`` gives
    the linear layers before the camera effects.
    """

    def __init__(
        self,
        camera: Camera,
        size: tuple[int, int] | None = None,
        *,
        mesh: Mesh | None = None,
        bounding_radius: float | None = None,
        centre: np.ndarray | None = None,
    ):
        import moderngl

        if size is not None and tuple(size) != camera.size:
            camera = camera.scaled(*size)
        self.camera = camera
        self._set_mesh(mesh, bounding_radius, centre)
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # moderngl raises plain Exception when EGL is missing
            from satpose.errors import SatposeError

            raise SatposeError(
                f"cannot create a headless OpenGL (EGL) context ({e}); install the system "
                "packages libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri (scripts/bootstrap.sh does)"
            ) from e
        from satpose.render.camera_effects import EffectsWork

        self.work = EffectsWork()  # scratch arrays of the camera effects, per renderer
        self._pinhole, self._maps = distortion.pinhole_plan(camera)
        self._limit = self._pinhole.size  # what the targets made below can hold
        # The sky (Earth) is smooth: rendered at half resolution for large images.
        self._sky_scale = 2 if camera.width >= 960 else 1
        self._setup_programs()
        self._setup_targets()
        self._sky_maps = (
            None if self._maps is None else distortion.low_maps(self._maps, self._sky_scale)
        )

    def _set_mesh(self, mesh: Mesh | None, radius: float | None, centre) -> None:
        """The mesh, its shadow volume, depth range and the points that frame it."""
        if mesh is None:
            self.mesh = tango_mesh()
            c = np.array(TANGO_CENTRE if centre is None else centre, dtype=np.float64)
            radius = BOUNDING_RADIUS if radius is None else radius
        else:
            self.mesh = mesh
            c, r = mesh_bounds(mesh) if centre is None else (np.asarray(centre, float), None)
            radius = radius or r or float(np.linalg.norm(mesh.vertices - c, axis=1).max())
        self.centre, self.radius = c, float(radius)
        # the depth range of Tango's renders, scaled to another object's size
        scale = 1.0 if mesh is None else self.radius / BOUNDING_RADIUS
        self._near, self._far = NEAR * scale, FAR * scale
        self._points = frame_points(self.mesh.vertices)

    # -- set-up -------------------------------------------------------------------------
    def _setup_programs(self) -> None:
        ctx = self.ctx
        self._prog = ctx.program(vertex_shader=shaders.VERT, fragment_shader=shaders.FRAG)
        self._shadow_prog = ctx.program(
            vertex_shader=shaders.SHADOW_VERT, fragment_shader=shaders.SHADOW_FRAG
        )
        self._earth_prog = ctx.program(
            vertex_shader=shaders.SCREEN_VERT, fragment_shader=shaders.EARTH_FRAG
        )
        self._resolve_prog = ctx.program(
            vertex_shader=shaders.SCREEN_VERT, fragment_shader=shaders.RESOLVE_FRAG
        )
        vbo = ctx.buffer(self.mesh.oriented().interleaved().tobytes())
        fmt = (vbo, "3f 3f 1f 3f", "in_pos", "in_normal", "in_mat", "in_anchor")
        self._vao = ctx.vertex_array(self._prog, [fmt])
        self._shadow_vao = ctx.vertex_array(self._shadow_prog, [(vbo, "3f 28x", "in_pos")])
        self._tri = tri = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], dtype=np.float32).tobytes())
        self._varied = None  # the randomised Earth (earth_shader.VariedEarth), made when needed
        self._earth_vao = ctx.vertex_array(self._earth_prog, [(tri, "2f", "in_xy")])
        self._resolve_vao = ctx.vertex_array(self._resolve_prog, [(tri, "2f", "in_xy")])
        crinkle = textures.crinkle_map()
        self._crinkle = ctx.texture(crinkle.shape[1::-1], 4, crinkle.astype("f2"), dtype="f2")
        self._bank = [
            ctx.texture(b.shape[1::-1], 2, b.astype("f2"), dtype="f2")
            for b in textures.earth_bank()
        ]
        for tex in (self._crinkle, *self._bank):
            tex.repeat_x = tex.repeat_y = True
        p = self._prog
        p["shadow_map"].value, p["crinkle_map"].value = 0, 1
        p["min_rod_px"].value = MIN_ROD_PX
        near, far = self._near, self._far
        p["depth_ab"].value = ((far + near) / (far - near), -2.0 * far * near / (far - near))
        self._earth_prog["bank_a"].value, self._earth_prog["bank_b"].value = 2, 3
        self._resolve_prog["samples"].value = 4

    def _setup_targets(self) -> None:
        ctx = self.ctx
        s = self._sky_scale
        pw, ph = self._pinhole.width, self._pinhole.height
        self._sky_size = (-(-pw // s), -(-ph // s))
        self._sky_fbo = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer(self._sky_size, 2, dtype="f2")]
        )
        # Framebuffers are cleared and resolved whole: llvmpipe does that with a
        # plain copy, and a part of one with a per-sample shader pass (far slower).
        self._shadows: dict[int, tuple] = {}
        self._windows: OrderedDict[tuple[int, int], tuple] = OrderedDict()
        self._resolved = None

    def _shadow_target(self, size: int):
        """The shadow depth texture and framebuffer of side ``size`` (made once)."""
        import moderngl

        if size not in self._shadows:
            tex = self.ctx.depth_texture((size, size))
            tex.compare_func = "<="  # a sampler2DShadow: 2x2 PCF in one fetch
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._shadows[size] = (tex, self.ctx.framebuffer(depth_attachment=tex))
        return self._shadows[size]

    # -- targets ------------------------------------------------------------------------
    def _targets(self, w: int, h: int):
        """The multisampled framebuffer and sample texture for a ``w`` x ``h`` window
        and the framebuffer its resolve is written to.

        The multisampled one is a square of the window's longer side rounded up to
        64 px (128 past 512; the last few sides are kept) and is cleared whole: llvmpipe
        clears a whole framebuffer with a memory fill and a part of one with a shader
        pass per sample. The resolve target is one, grown with the largest window:
        the resolve pass writes the window only."""
        n = max(w, h)
        side = -(-n // (64 if n <= 512 else 128)) * (64 if n <= 512 else 128)
        key = (min(side, self._pinhole.width), min(side, self._pinhole.height))
        ctx = self.ctx
        if key in self._windows:
            self._windows.move_to_end(key)
        else:
            tex = ctx.texture(key, 4, samples=SAMPLES, dtype="f2")
            depth = ctx.depth_renderbuffer(key, samples=SAMPLES)
            fbo = ctx.framebuffer(color_attachments=[tex], depth_attachment=depth)
            self._windows[key] = (fbo, tex, depth)
            if len(self._windows) > _WINDOW_CACHE:
                for obj in self._windows.popitem(last=False)[1]:
                    obj.release()
        old = self._resolved.size if self._resolved is not None else (0, 0)
        if old[0] < w or old[1] < h:
            size = (max(old[0], -(-w // 256) * 256), max(old[1], -(-h // 256) * 256))
            if self._resolved is not None:
                self._resolved.color_attachments[0].release()
                self._resolved.release()
            self._resolved = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer(size, 4, dtype="f2")]
            )
        fbo, tex, _ = self._windows[key]
        return fbo, tex, self._resolved

    def _crop(self, R: np.ndarray, t: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel window ``(x0, y0, x1, y1)`` (exclusive ends) of the pinhole image that
        holds the spacecraft, from its projected vertices (plus 2 px: widened rods,
        multisampling); None when out of view."""
        cam = self._pinhole
        p = self._points @ R.T + t
        if np.any(p[:, 2] <= self._near):
            return (0, 0, cam.width, cam.height)
        u = cam.fx * p[:, 0] / p[:, 2] + cam.cx
        v = cam.fy * p[:, 1] / p[:, 2] + cam.cy
        x0, x1 = max(int(np.floor(u.min())) - 2, 0), min(int(np.ceil(u.max())) + 3, cam.width)
        y0, y1 = max(int(np.floor(v.min())) - 2, 0), min(int(np.ceil(v.max())) + 3, cam.height)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1

    def _shadow_size(self, R: np.ndarray, t: np.ndarray) -> int:
        """Shadow map side (a power of two) giving about SHADOW_TEXELS_PER_PIXEL
        texels per image pixel across the spacecraft at its nearest point."""
        z = max(float((self._points @ R.T + t)[:, 2].min()), self._near)
        need = SHADOW_TEXELS_PER_PIXEL * 2.0 * 1.05 * self.radius * self._pinhole.fx / z
        return int(min(max(2 ** int(np.ceil(np.log2(max(need, 1.0)))), MIN_SHADOW), SHADOW_SIZE))

    # -- rendering ----------------------------------------------------------------------
    def _earth_program(self, scene: SceneParams) -> tuple:
        """The Earth's program and vertex array, its textures bound, and its surface's
        uniforms: the fixed Earth, or the randomised one of ``scene.earth_look``."""
        e = scene.earth
        direction, rotation = np.asarray(e.direction), np.asarray(e.rotation).reshape(3, 3)
        if scene.earth_look is not None:
            if self._varied is None:
                from satpose.render.earth_shader import VariedEarth

                self._varied = VariedEarth(self.ctx, shaders.SCREEN_VERT, self._tri)
            return self._varied.use(scene.earth_look, direction, rotation, e.altitude_km)
        self._bank[0].use(location=2)
        self._bank[1].use(location=3)
        return self._earth_prog, self._earth_vao, textures.earth_chart(direction, rotation)

    def _sky(self, scene: SceneParams, sun: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Radiance and Earth coverage of the sky at its resolution, in the output
        camera's pixels (None for a uniform sky)."""
        import cv2
        import moderngl

        if scene.earth is None:
            return None
        cam, e, s = self._pinhole, scene.earth, self._sky_scale
        ep, vao, uniforms = self._earth_program(scene)
        # exact pixel-centre mapping of a 1/s image: u' = (u + 0.5) / s - 0.5
        ep["K"].value = (cam.fx / s, cam.fy / s, (cam.cx + 0.5) / s - 0.5, (cam.cy + 0.5) / s - 0.5)
        dist = (EARTH_RADIUS_KM + e.altitude_km) / EARTH_RADIUS_KM
        ep["earth_centre"].value = tuple(np.asarray(e.direction) * dist)
        for name, value in uniforms.items():
            ep[name].write(np.ascontiguousarray(value, dtype=np.float32).tobytes())
        ep["sun"].value = tuple(sun)
        ep["gain"].value = scene.sun_intensity
        ep["background"].value = scene.look.background_level
        self.ctx.disable(moderngl.DEPTH_TEST)
        self._sky_fbo.use()
        self._sky_fbo.clear(0.0, 0.0, 0.0, 0.0)
        vao.render(moderngl.TRIANGLES, vertices=3)
        bw, bh = self._sky_size
        raw = self._sky_fbo.read(components=2, dtype="f2")
        sky = np.frombuffer(raw, dtype=np.float16).reshape(bh, bw, 2).astype(np.float32)
        if self._sky_maps is not None:
            sky = cv2.remap(sky, *self._sky_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return np.ascontiguousarray(sky[..., 0]), np.ascontiguousarray(sky[..., 1])

    def _set_uniforms(self, R, t, sun, scene: SceneParams, window) -> int:
        """Pose, light and material uniforms; returns the shadow map's side."""
        look = scene.look
        L = _sun_frame(sun)
        centre = R @ self.centre + t
        for prog in (self._prog, self._shadow_prog):
            _write_mat3(prog["R"], R)
            prog["t"].value = tuple(t)
            _write_mat3(prog["L"], L)
            prog["centre"].value = tuple(centre)
            prog["extent"].value = 1.05 * self.radius
        cam, (x0, y0, x1, y1) = self._pinhole, window
        size = self._shadow_size(R, t)
        p = self._prog
        p["K"].value = (cam.fx, cam.fy, cam.cx - x0, cam.cy - y0)
        p["size"].value = (float(x1 - x0), float(y1 - y0))
        p["z_ref"].value = float(centre[2])
        p["sun"].value = tuple(sun)
        p["sun_intensity"].value = scene.sun_intensity
        ed = np.asarray(scene.earth_light_dir, dtype=np.float64)
        p["earth_dir"].value = tuple(ed / np.linalg.norm(ed))
        p["ambient"].value = scene.ambient
        p["bias_scale"].value = SHADOW_SIZE / size
        p["mat_mli"].value = (look.mli_albedo, look.mli_specular, look.mli_shininess)
        p["mat_solar"].value = (look.solar_albedo, look.solar_specular, look.solar_shininess)
        p["mat_rod"].value = (look.rod_albedo, look.rod_specular, 30.0)
        p["mat_struct"].value = (look.structure_albedo, 0.3, 20.0)
        p["crinkle"].value = look.mli_crinkle
        p["crinkle_freq"].value = look.crinkle_scale / textures.CRINKLE_PERIOD_M
        return size

    def _spacecraft(self, R, t, sun, scene: SceneParams):
        """Window (pinhole pixels) and the spacecraft's radiance, coverage and depth
        there, or None when it is out of view."""
        import moderngl

        window = self._crop(R, t)
        if window is None:
            return None
        ctx = self.ctx
        x0, y0, x1, y1 = window
        cw, ch = x1 - x0, y1 - y0
        size = self._set_uniforms(R, t, sun, scene, window)
        ctx.enable(moderngl.DEPTH_TEST)
        shadow_tex, shadow_fbo = self._shadow_target(size)
        shadow_fbo.use()
        shadow_fbo.clear(depth=1.0)
        self._shadow_vao.render(moderngl.TRIANGLES)  # both faces: no light leaks
        msaa, samples, resolved = self._targets(cw, ch)
        shadow_tex.use(location=0)
        self._crinkle.use(location=1)
        msaa.viewport = (0, 0, *msaa.size)
        msaa.use()
        msaa.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        msaa.viewport = (0, 0, cw, ch)
        msaa.use()
        if self.mesh.closed:  # closed, outward-wound mesh: back faces never show
            ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "cw"  # image rows run down the framebuffer: windings mirror
        self._vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.CULL_FACE)
        ctx.disable(moderngl.DEPTH_TEST)
        resolved.viewport = (0, 0, cw, ch)
        resolved.use()
        samples.use(location=4)
        self._resolve_vao.render(moderngl.TRIANGLES, vertices=3)
        raw = resolved.read(viewport=(0, 0, cw, ch), components=3, dtype="f2")
        sc = np.frombuffer(raw, dtype=np.float16).reshape(ch, cw, 3).astype(np.float32)
        # channel 2 is the coverage-weighted mean of the covered samples' z - z_ref
        return window, sc[..., 0], sc[..., 1], sc[..., 2]

    def _to_output(self, window, rad, cov, zsum):
        """The spacecraft's window, radiance, coverage and depth from pinhole to output
        pixels, through the inverse distortion (without one: unchanged, and the depth
        left as ``zsum``)."""
        if self._maps is None:
            return window, rad, cov, None
        out = distortion.output_window(window, self._pinhole, self.camera)
        if out is None:
            return None, None, None, None
        z_ref = np.float32(self._prog["z_ref"].value)
        depth = np.where(cov > 0, z_ref + zsum / np.maximum(cov, 1e-6), BACKGROUND_DEPTH)
        return out, *distortion.remap_window(self._maps, window, out, rad, cov, depth)

    def layers(self, q: np.ndarray, r: np.ndarray, scene: SceneParams) -> RenderLayers:
        """Linear layers of the pose ``(q, r)`` under ``scene``, in ``self.camera``."""
        R = matrix_from_quat(np.asarray(q, dtype=np.float64))
        t = np.asarray(r, dtype=np.float64)
        sun = np.asarray(scene.sun, dtype=np.float64)
        sun = sun / np.linalg.norm(sun)
        sky = self._sky(scene, sun)
        sc = self._spacecraft(R, t, sun, scene)
        return self._layers(scene, sky, None if sc is None else (sc, self._to_output(*sc)))

    def sky_layers(self, scene: SceneParams) -> RenderLayers:
        """Layers of ``scene``'s background alone (Earth or sky), no spacecraft."""
        sun = np.asarray(scene.sun, dtype=np.float64)
        return self._layers(scene, self._sky(scene, sun / np.linalg.norm(sun)), None)

    def _layers(self, scene: SceneParams, sky, sc) -> RenderLayers:
        """``sc``: the spacecraft's pass and its output-camera form, or None."""
        none = np.zeros((0, 0), dtype=np.float32)
        window, rad, cov, depth = (None,) * 4 if sc is None else sc[1]
        return RenderLayers(
            size=self.camera.size,
            sky=None if sky is None else sky[0],
            sky_level=float(scene.look.background_level),
            sky_scale=self._sky_scale if sky is not None else 1,
            sky_earth=None if sky is None else sky[1],
            window=window,
            sc_radiance=none if window is None else rad,
            sc_coverage=none if window is None else cov,
            sc_zsum=none if window is None else (sc[0][3] if depth is None else None),
            z_ref=float(self._prog["z_ref"].value),
            sc_depth_given=None if window is None else depth,
        )

    def render(
        self, q: np.ndarray, r: np.ndarray, scene: SceneParams | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The final 8-bit grayscale image and the 8-bit mask (0 / 255) of a pose
        (``scene`` defaults to a black sky with the sun behind the camera)."""
        from satpose.render.camera_effects import apply_camera_effects

        scene = SceneParams() if scene is None else scene
        lay = self.layers(q, r, scene)
        return apply_camera_effects(lay, scene, self.camera, self.work), lay.mask

    def use_camera(self, camera: Camera) -> None:
        """Render through ``camera`` from now on: a pinhole camera (no distortion, as
        this renderer's) no larger than the one it was made with, typically a window
        of a larger camera (the same focal lengths, the principal point shifted), so
        that a crop is rendered at its own resolution."""
        if any(camera.dist) or self._maps is not None:
            raise ValueError("use_camera: pinhole cameras only (no distortion)")
        if camera.width > self._limit[0] or camera.height > self._limit[1]:
            raise ValueError(f"use_camera: {camera.size} is larger than {self._limit}")
        self.camera = self._pinhole = camera

    def release(self) -> None:
        """Free the OpenGL context."""
        self.ctx.release()


__all__ = ["BACKGROUND_DEPTH", "RenderLayers", "Renderer", "keypoint_visibility"]
