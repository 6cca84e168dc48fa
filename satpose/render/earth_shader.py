"""GLSL of the randomised Earth: one program per family (``#define FAMILY``, so no
family pays for another's branches), fed by the bank of
:mod:`satpose.render.earth_bank` and the uniforms of
:func:`satpose.render.earth_look.earth_uniforms`.

The sphere, the chart about the point below the camera and the limb are those of
the fixed Earth (:data:`satpose.render.shaders.EARTH_FRAG`); what changes is the
surface: two fetches (three for ``swirl``: its clouds turn, its land does not)
combined per family, then albedo contrast, sun glint on the ocean, a terminator of
drawn width, limb haze and a veil of haze over the disc.
"""

from __future__ import annotations

import numpy as np

from satpose.render.earth_look import FAMILIES, EarthLook, earth_uniforms

_SOURCE = """
#version 330
#define FAMILY {family}
uniform vec4 K;
uniform vec3 earth_centre;
uniform vec3 earth_axis;
uniform vec3 chart_c;
uniform vec3 chart_a;
uniform vec3 chart_b;
uniform vec4 layer_m[2];
uniform vec2 layer_o[2];
uniform sampler2D bank_a;  // coarse: land, ridged, big clouds, warp
uniform sampler2D bank_b;  // fine: fine clouds, detail, cells, turbulence
uniform vec3 sun;
uniform float gain;
uniform float background;
uniform vec4 clouds;  // cover threshold (spreads), edge half-width, albedo, detail
uniform vec4 ground;  // ocean albedo, land albedo, land threshold (spreads), contrast
uniform vec4 air;     // limb haze, veil, terminator width, limb brightness
uniform vec4 flow;    // warp, latitude bands, swirl turn, swirl radius
uniform vec4 eyes;    // two cyclone centres (chart coordinates)
uniform vec2 glint;   // sun glint strength, exponent
out vec4 frag;

const float S = 0.11;  // spread of the bank's fbm fields (earth_bank.FIELD_STD)
vec2 layer(vec4 m, vec2 o, vec2 q) {{ return vec2(dot(m.xy, q), dot(m.zw, q)) + o; }}
float z(float v) {{ return (v - 0.5) / S; }}
float edge(float x) {{ return smoothstep(clouds.x - clouds.y, clouds.x + clouds.y, x); }}
vec2 swirl(vec2 q, vec2 c) {{
    vec2 d = q - c;
    float ang = flow.z * exp(-length(d) / flow.w);
    float cs = cos(ang), sn = sin(ang);
    return c + vec2(cs * d.x - sn * d.y, sn * d.x + cs * d.y);
}}
void main() {{
    vec2 uv = gl_FragCoord.xy - 0.5;
    vec3 d = normalize(vec3((uv.x - K.z) / K.x, (uv.y - K.w) / K.y, 1.0));
    float b = dot(d, earth_centre);
    float c = dot(earth_centre, earth_centre) - 1.0;
    float disc = b * b - c;
    if (disc < 0.0 || b < 0.0) {{
        float miss = sqrt(max(c + 1.0 - b * b, 0.0)) - 1.0;
        float haze = exp(-max(miss, 0.0) / 0.008) * (b > 0.0 ? 1.0 : 0.0);
        vec3 pc = normalize(b * d - earth_centre);
        float lit = smoothstep(-0.15, 0.25, dot(pc, sun));
        frag = vec4(background + gain * air.w * haze * lit, 0.0, 0.0, 0.0);
        return;
    }}
    vec3 p = (b - sqrt(disc)) * d - earth_centre;
    vec2 q = 2.0 * vec2(dot(p, chart_a), dot(p, chart_b)) / (1.0 + dot(p, chart_c));
    float lat = asin(clamp(dot(p, earth_axis), -1.0, 1.0));
    vec4 a = texture(bank_a, layer(layer_m[0], layer_o[0], q));
#if FAMILY == 2
    vec2 qs = swirl(swirl(q, eyes.xy), eyes.zw);
    vec4 s = texture(bank_a, layer(layer_m[0], layer_o[0], qs));
    float eye = min(length(q - eyes.xy), length(q - eyes.zw)) / flow.w;
#else
    vec2 qs = q;
    vec4 s = a;
#endif
    vec4 f = texture(bank_b, layer(layer_m[1], layer_o[1], qs) + flow.x * (s.wz - 0.5));
    float bands = flow.y * sin(lat * 7.0 + 4.0 * s.z);
    float land, cloud, lit_land;
#if FAMILY == 0  // value noise, today's look
    land = smoothstep(ground.z - 0.3, ground.z + 0.3, z(a.x) + 0.08 * z(f.x));
    float base = (0.5 * z(s.z) + 0.3 * z(f.x) + 0.2 * z(f.y) + 0.2 * z(s.z) * z(f.x)) / 0.65;
    cloud = edge(base + bands);
    cloud *= mix(1.0, 0.45 + 0.55 * smoothstep(0.3, 0.7, 0.5 * f.x + 0.5 * f.y), clouds.w);
    lit_land = ground.y * (0.75 + 0.5 * smoothstep(0.3, 0.7, f.x));
#elif FAMILY == 1  // ridged continents, turbulent clouds
    land = smoothstep(ground.z - 0.06, ground.z + 0.06, z(a.x) + 0.35 * (a.y - 0.5) / 0.15);
    float ridge = smoothstep(0.6, 0.9, a.y);
    lit_land = ground.y * (0.6 + 0.5 * smoothstep(0.35, 0.65, f.w) + 0.9 * ridge);
    cloud = edge(0.6 * z(s.z) + 0.8 * z(f.w) + bands);
    cloud *= mix(1.0, smoothstep(0.35, 0.6, f.y), clouds.w);
#elif FAMILY == 2  // cloud-dominated, cyclones
    land = smoothstep(ground.z - 0.3, ground.z + 0.3, z(a.x));
    lit_land = ground.y * (0.8 + 0.4 * smoothstep(0.3, 0.7, f.y));
    float base = (0.55 * z(s.z) + 0.45 * z(f.x) + 0.25 * z(f.y)) / 0.75;
    cloud = edge(base + bands) * smoothstep(0.15, 0.45, eye);
    cloud *= mix(1.0, 0.6 + 0.4 * smoothstep(0.3, 0.7, f.w), clouds.w);
#elif FAMILY == 3  // flat ocean under haze, thin clouds
    land = smoothstep(ground.z - 0.4, ground.z + 0.4, z(a.x));
    lit_land = ground.y * (0.9 + 0.2 * smoothstep(0.3, 0.7, f.y));
    cloud = edge(0.7 * z(s.z) + 0.7 * z(f.x) + bands);
    cloud *= mix(1.0, 0.3 + 0.7 * smoothstep(0.4, 0.65, f.y), clouds.w);
#else  // marine stratocumulus cells over the ocean (held out)
    land = smoothstep(ground.z - 0.3, ground.z + 0.3, z(a.x) + 0.08 * z(f.x));
    lit_land = ground.y * (0.75 + 0.5 * smoothstep(0.3, 0.7, f.x));
    float deck = edge((z(s.z) + 0.5 * z(s.w)) / 1.118 + bands);
    float closed = 1.0 - smoothstep(0.3, 0.75, f.z);
    float open = smoothstep(0.35, 0.7, f.z);
    cloud = deck * mix(closed, open, clouds.w) * (0.75 + 0.25 * smoothstep(0.3, 0.7, f.y));
#endif
    float mu = dot(p, sun);
    vec3 h = normalize(sun - d);
    float sea = (1.0 - land) * (1.0 - cloud);
    float shine = glint.x * pow(max(dot(p, h), 0.0), glint.y) * sea;
    float albedo = mix(mix(ground.x, lit_land, land), clouds.z, cloud);
    albedo = max(0.25 + (albedo - 0.25) * ground.w, 0.0);
    float day = smoothstep(-0.3 * air.z, air.z, mu) * (0.25 + 0.75 * clamp(mu, 0.0, 1.0));
    float view_mu = clamp(-dot(d, p), 0.0, 1.0);
    float haze = clamp(air.y + air.x * pow(1.0 - view_mu, 4.0), 0.0, 1.0);
    float radiance = gain * ((albedo * day + shine * clamp(mu * 4.0, 0.0, 1.0)) * (1.0 - haze)
                             + 0.4 * haze * smoothstep(-0.1, 0.3, mu));
    frag = vec4(background + radiance, 1.0, 0.0, 0.0);
}}
"""


def earth_source(family: str) -> str:
    """The fragment shader of ``family`` (one of :data:`FAMILIES`)."""
    return _SOURCE.format(family=FAMILIES.index(family))


class VariedEarth:
    """The randomised Earth of one OpenGL context: the bank's textures and one
    program per family, each made when first needed (a renderer that draws only the
    fixed Earth makes none)."""

    def __init__(self, ctx, vertex_shader: str, triangle) -> None:
        from satpose.render import earth_bank

        self.ctx, self._vert, self._tri = ctx, vertex_shader, triangle
        self._programs: dict[str, tuple] = {}
        self._coarse = [
            self._texture(earth_bank.coarse_slot(k)) for k in range(len(earth_bank.COARSE_SLOTS))
        ]
        self._fine = [
            self._texture(earth_bank.fine_slot(k)) for k in range(len(earth_bank.FINE_SLOTS))
        ]

    def _texture(self, data):
        tex = self.ctx.texture(data.shape[1::-1], 4, data.astype("f2"), dtype="f2")
        tex.repeat_x = tex.repeat_y = True
        return tex

    def use(
        self, look: EarthLook, direction: np.ndarray, rotation: np.ndarray, altitude_km: float
    ) -> tuple:
        """Bind ``look``'s bank slots (texture units 2 and 3); its family's program and
        vertex array, and the uniforms of that Earth (those the program uses)."""
        if look.family not in self._programs:
            source = earth_source(look.family)
            prog = self.ctx.program(vertex_shader=self._vert, fragment_shader=source)
            prog["bank_a"].value, prog["bank_b"].value = 2, 3
            vao = self.ctx.vertex_array(prog, [(self._tri, "2f", "in_xy")])
            self._programs[look.family] = (prog, vao)
        self._coarse[look.coarse].use(location=2)
        self._fine[look.fine].use(location=3)
        prog, vao = self._programs[look.family]
        uniforms = earth_uniforms(look, direction, rotation, altitude_km)
        return prog, vao, {k: v for k, v in uniforms.items() if k in prog}


__all__ = ["VariedEarth", "earth_source"]
