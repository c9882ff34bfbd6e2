// ---- the viewer: a flat patch or a sphere under one distant light ---------------
// Appended to a material's generated network code (shader.py); it calls nb_btf and
// nb_uv_prime only. Modes (u_mode):
//   0 display (exposure, sRGB)   1 linear radiance   2 query (u, v, lod, hit)
//   3 query light (patch frame)  4 query view        5 display of |uv' - uv| in texels
//   10 evaluate: B of the query texture's queries  11 evaluate: uv' of the queries
uniform int u_mode;
uniform vec2 u_size;            // viewport, pixels
uniform vec3 u_eye, u_right, u_up, u_forward;
uniform float u_tan_half;       // tan(vertical field of view / 2)
uniform int u_shape;            // 0 plane (the square [-1, 1]^2 at z = 0), 1 unit sphere
uniform vec3 u_light;           // unit, world frame, toward the light
uniform float u_gain;           // 2^exposure times the light's irradiance
uniform float u_tiling;         // tiles across the patch (the sphere's u: twice that)
uniform int u_lod_fixed;        // 1: u_lod is the level; 0: footprint level + u_lod
uniform float u_lod;
uniform vec2 u_lod_range;       // the trained range; the view's levels are clamped to it
uniform bool u_parallax;
uniform int u_resolution;       // texels per side of the finest level
uniform highp sampler2D u_queries;   // evaluate: 3 texels per query
uniform int u_query_width;      // queries per row of the output
out vec4 o_color;

const float PI = 3.14159265358979;

// sRGB transfer curve (neubtf_mi.color.srgb_encode)
vec3 srgb(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    return mix(1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, 12.92 * x, lessThanEqual(x, vec3(0.0031308)));
}

// The camera ray's hit: uv (before tiling), the patch frame (t, b, n); false on a miss.
bool hit(vec2 pixel, out vec2 uv, out mat3 frame, out vec3 p) {
    vec2 ndc = (2.0 * pixel - u_size) / u_size.y;
    vec3 d = normalize(u_forward + u_tan_half * (ndc.x * u_right + ndc.y * u_up));
    uv = vec2(0.0);
    frame = mat3(1.0);
    p = vec3(0.0);
    if (u_shape == 0) {
        if (abs(d.z) < 1e-12) return false;
        float s = -u_eye.z / d.z;
        p = u_eye + s * d;
        if (s <= 0.0 || abs(p.x) > 1.0 || abs(p.y) > 1.0) return false;
        uv = 0.5 * (p.xy + 1.0);
        return u_eye.z > 0.0;          // the patch is seen from above only
    }
    float b = dot(u_eye, d);
    float c = dot(u_eye, u_eye) - 1.0;
    float disc = b * b - c;
    if (disc < 0.0) return false;
    float s = -b - sqrt(disc);
    if (s <= 0.0) return false;
    p = normalize(u_eye + s * d);
    float phi = atan(p.y, p.x);
    float theta = acos(clamp(p.z, -1.0, 1.0));
    uv = vec2(phi / (2.0 * PI) + 0.5, 1.0 - theta / PI);
    vec3 t = vec3(-sin(phi), cos(phi), 0.0);
    if (length(p.xy) < 1e-6) t = vec3(0.0, 1.0, 0.0);
    vec3 bt = cross(p, t);             // t x bt = n: +u, +v, normal
    frame = mat3(t, bt, p);
    return true;
}

void main() {
    if (u_mode >= 10) {                // evaluate the query texture's queries
        ivec2 px = ivec2(gl_FragCoord.xy);
        vec4 a = texelFetch(u_queries, ivec2(3 * px.x, px.y), 0);
        vec4 l = texelFetch(u_queries, ivec2(3 * px.x + 1, px.y), 0);
        vec4 v = texelFetch(u_queries, ivec2(3 * px.x + 2, px.y), 0);
        // 12 floats per query: u v lx ly | lz vx vy vz | lod 0 0 0
        vec2 uv = a.xy;
        vec3 wi = vec3(a.z, a.w, l.x);
        vec3 wo = vec3(l.y, l.z, l.w);
        float lod = v.x;
        if (u_mode == 10) o_color = vec4(nb_btf(uv, wi, wo, lod, u_parallax), 1.0);
        else o_color = vec4(nb_uv_prime(uv, wo, lod, u_parallax), 0.0, 1.0);
        return;
    }
    vec2 uv;
    mat3 frame;
    vec3 p;
    bool ok = hit(gl_FragCoord.xy, uv, frame, p);
    float su = u_shape == 1 ? 2.0 * u_tiling : u_tiling;
    vec2 tuv = uv * vec2(su, u_tiling);
    // Level of detail from the pixel footprint (render/lod.py, axis "mean"):
    // log2 sqrt|det [duv/dx duv/dy]| in finest texels; the sphere's seam folded.
    vec2 dx = dFdx(tuv), dy = dFdy(tuv);
    dx.x -= su * round(dx.x / su);
    dy.x -= su * round(dy.x / su);
    float det = abs(dx.x * dy.y - dx.y * dy.x) * float(u_resolution * u_resolution);
    float lod = u_lod_fixed == 1 ? u_lod : log2(sqrt(det)) + u_lod;
    if (isnan(lod)) lod = u_lod;
    lod = clamp(lod, u_lod_range.x, u_lod_range.y);
    if (!ok) {
        o_color = u_mode == 0 ? vec4(0.13, 0.13, 0.14, 1.0) : vec4(0.0);
        return;
    }
    vec3 wi = u_light * frame;         // world -> patch frame (transpose)
    vec3 wo = normalize(u_eye - p) * frame;
    if (u_mode == 2) { o_color = vec4(tuv, lod, 1.0); return; }
    if (u_mode == 3) { o_color = vec4(wi, 1.0); return; }
    if (u_mode == 4) { o_color = vec4(wo, 1.0); return; }
    if (u_mode == 5) {
        vec2 w = vec2(nb_wrap_unit(tuv.x), nb_wrap_unit(tuv.y));
        vec2 shift = nb_uv_prime(w, wo, lod, true) - w;
        float texels = length(shift) * float(u_resolution);
        o_color = vec4(srgb(vec3(texels / 4.0, texels / 16.0, 0.25 * float(wo.z > 0.0))), 1.0);
        return;
    }
    vec3 radiance = nb_btf(tuv, wi, wo, lod, u_parallax) * u_gain;
    o_color = u_mode == 1 ? vec4(radiance, 1.0) : vec4(srgb(radiance), 1.0);
}
