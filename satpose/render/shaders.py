"""GLSL sources of the renderer: the spacecraft (vertex, fragment), its shadow map,
the resolve of its samples, and the Earth.

Noise comes from pre-computed textures (:mod:`satpose.render.textures`): one fetch
instead of dozens of hashes per pixel, which is what a software rasteriser such as
Mesa's llvmpipe spends its time on.
"""

from __future__ import annotations

VERT = """
#version 330
uniform mat3 R;
uniform vec3 t;
uniform vec4 K;      // fx, fy, cx, cy
uniform vec2 size;   // W, H of the viewport
uniform vec2 depth_ab;
in vec3 in_pos;
in vec3 in_normal;
in float in_mat;
in vec3 in_anchor;
uniform float min_rod_px;
out vec3 v_cam;
out vec3 v_normal;
out vec3 v_body;
out vec2 v_face;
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
    // the face's own plane (flat faces: the body axis nearest the normal drops out)
    vec3 an = abs(in_normal);
    v_face = an.z >= max(an.x, an.y) ? in_pos.xy : (an.x >= an.y ? in_pos.yz : in_pos.xz);
    v_mat = int(in_mat + 0.5);
    // OpenCV pinhole to clip space: pixel centre u maps to window x = u + 0.5.
    gl_Position = vec4((2.0 * K.x * p.x + (2.0 * K.z + 1.0 - size.x) * p.z) / size.x,
                       (2.0 * K.y * p.y + (2.0 * K.w + 1.0 - size.y) * p.z) / size.y,
                       depth_ab.x * p.z + depth_ab.y,
                       p.z);
}
"""

SHADOW_VERT = """
#version 330
uniform mat3 R;
uniform vec3 t;
uniform mat3 L;      // rows: light x, light y, towards the sun (camera frame)
uniform vec3 centre;
uniform float extent;
in vec3 in_pos;
void main() {
    vec3 q = L * (R * in_pos + t - centre) / extent;
    gl_Position = vec4(q.x, q.y, -q.z, 1.0);
}
"""

SHADOW_FRAG = """
#version 330
void main() {}
"""

FRAG = """
#version 330
uniform vec3 sun;
uniform float sun_intensity;
uniform vec3 earth_dir;
uniform float ambient;
uniform mat3 L;
uniform vec3 centre;
uniform float extent;
uniform sampler2DShadow shadow_map;
uniform float bias_scale;    // texel size relative to a full-size shadow map
uniform sampler2D crinkle_map;
uniform float crinkle_freq;  // texture periods per metre
uniform float z_ref;         // depth is written relative to this camera z
// material table: albedo, specular, shininess per material id
uniform vec3 mat_mli;
uniform vec3 mat_solar;
uniform vec3 mat_rod;
uniform vec3 mat_struct;
uniform float crinkle;
in vec3 v_cam;
in vec3 v_normal;
in vec3 v_body;
in vec2 v_face;
in float v_thin;
flat in int v_mat;
out vec4 frag;

float hash(vec3 p) {
    p = fract(p * 0.3183099 + vec3(0.1, 0.2, 0.3));
    p *= 17.0;
    return fract(p.x * p.y * p.z * (p.x + p.y + p.z));
}
float lit_fraction(vec3 p, vec3 n) {
    vec3 q = L * (p - centre) / extent;
    vec2 uv = q.xy * 0.5 + 0.5;
    float d = (-q.z) * 0.5 + 0.5;
    // the same bias in texels whatever the shadow map's size
    float bias = (0.002 + 0.004 * (1.0 - clamp(dot(n, sun), 0.0, 1.0))) * bias_scale;
    // one comparison fetch: 2x2 percentage-closer filtering in the sampler
    return texture(shadow_map, vec3(uv, d - bias));
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_cam);
    if (dot(n, view) < 0.0) n = -n;
    vec3 m = mat_struct;
    if (v_mat == 0) {
        m = mat_mli;
        // Crinkled multi-layer insulation: wrinkles tilt the normal in patches.
        vec3 w = texture(crinkle_map, v_face * crinkle_freq).rgb;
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
    frag = vec4(radiance, 1.0, v_cam.z - z_ref, 0.0);
}
"""

SCREEN_VERT = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 0.0, 1.0); }
"""

RESOLVE_FRAG = """
#version 330
uniform sampler2DMS samples;  // the spacecraft pass, SAMPLES = 4 per pixel
out vec4 frag;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    frag = 0.25 * (texelFetch(samples, p, 0) + texelFetch(samples, p, 1)
                   + texelFetch(samples, p, 2) + texelFetch(samples, p, 3));
}
"""

EARTH_FRAG = """
#version 330
uniform vec4 K;            // fx, fy, cx, cy
uniform vec3 earth_centre; // camera frame, in Earth radii
uniform vec3 earth_axis;   // camera frame: the Earth's rotation axis (latitude bands)
uniform vec3 chart_c;      // camera frame: the point of the sphere below the camera
uniform vec3 chart_a;      // ... and two tangent axes there (north, east)
uniform vec3 chart_b;
uniform vec4 layer_m[2];   // per texture: 2x2 matrix from chart to texture coordinates
uniform vec2 layer_o[2];   // ... and offset
uniform sampler2D bank_a;  // land, big clouds (textures.earth_bank)
uniform sampler2D bank_b;  // fine clouds, detail
uniform vec3 sun;
uniform float gain;
uniform float background;
out vec4 frag;

vec2 layer(vec4 m, vec2 o, vec2 q) { return vec2(dot(m.xy, q), dot(m.zw, q)) + o; }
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
    // Clouds over ocean and land, from ~1000 km down to ~1 km on a 6371 km sphere:
    // the texture bank on a stereographic chart about the point below the camera
    // (in Earth radii; no Earth raster small enough ships with a package).
    vec2 q = 2.0 * vec2(dot(p, chart_a), dot(p, chart_b)) / (1.0 + dot(p, chart_c));
    vec2 a = texture(bank_a, layer(layer_m[0], layer_o[0], q)).rg;
    vec2 f = texture(bank_b, layer(layer_m[1], layer_o[1], q)).rg;
    float big = a.y, fine = f.x, detail = f.y;
    float land = smoothstep(0.50, 0.56, a.x + 0.08 * fine);
    float cloud_base = 0.5 * big + 0.3 * fine + 0.2 * detail + 0.2 * big * fine;
    float lat = asin(clamp(dot(p, earth_axis), -1.0, 1.0));
    float bands = 0.5 + 0.5 * sin(lat * 7.0 + 4.0 * big);
    float cloud = smoothstep(0.47, 0.58, cloud_base + 0.10 * (bands - 0.5));
    cloud *= 0.45 + 0.55 * smoothstep(0.3, 0.7, 0.5 * fine + 0.5 * detail);
    float albedo = mix(mix(0.04, 0.13 + 0.1 * fine, land), 0.9, cloud);
    float mu = dot(p, sun);
    float day = smoothstep(-0.02, 0.12, mu) * (0.25 + 0.75 * clamp(mu, 0.0, 1.0));
    // Limb haze: the atmosphere brightens and flattens the disc near the horizon.
    float view_mu = clamp(-dot(d, p), 0.0, 1.0);
    float haze = pow(1.0 - view_mu, 4.0) * 0.5;
    float radiance = gain * (albedo * day * (1.0 - haze) + 0.4 * haze * smoothstep(-0.1, 0.3, mu));
    frag = vec4(background + radiance, 1.0, 0.0, 0.0);
}
"""

__all__ = [
    "EARTH_FRAG",
    "FRAG",
    "RESOLVE_FRAG",
    "SCREEN_VERT",
    "SHADOW_FRAG",
    "SHADOW_VERT",
    "VERT",
]
