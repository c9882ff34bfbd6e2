"""A neural BTF as GLSL: shader code generated from a weights file's header, and
the float arrays that code reads, laid out for WebGL2.

One definition of the networks: :func:`network_glsl` writes the GLSL of a
material from its configuration (sizes, activation, pyramid mode, parallax,
visibility module, analytic lobe, angular inputs), and :func:`network_arrays`
lays the file's arrays out where that code reads them. Nothing is written per configuration by
hand. Each GLSL function mirrors one Dr.Jit function of the model:

==========================  ===============================================
GLSL                        Dr.Jit (``neubtf_mi.model``)
==========================  ===============================================
``nb_wrap_unit``            ``pyramid.wrap_unit``
``nb_taps``, ``nb_gather``  ``pyramid.bilinear`` (periodic, one level)
``nb_features_<module>``    ``NeuralPyramid.sample`` (per-query ``lod``)
``nb_sine``                 ``mlp.Sine`` (its phase reduction and
                            ``mlp._sin_two_pi_reduced``'s polynomial)
``nb_mlp_<module>``         ``mlp.evaluate`` (Linear, activation, ..., Linear)
``nb_lookup_uv``            ``NeuralBTF.lookup_uv`` (the parallax shift)
``nb_lobe``                 ``lobe.reflectance`` (configuration 5's GGX lobe)
``nb_rho``                  ``NeuralBTF._rho`` (decoder, lobe, visibility module)
``nb_btf``                  ``NeuralBTF.eval`` (``reflectance`` times cos)
==========================  ===============================================

Layout. GLSL works on ``vec4`` chunks:

* Every module's pyramid goes into one ``RGBA32F`` texture (``nb_pyr``), read
  with ``texelFetch`` as a flat array of ``vec4``: level ``k`` of a module is
  ``size_k² × G`` texels (``G = ceil(channels / 4)``, padded with zeros),
  row-major, starting at a per-level offset written into the code.
* An MLP's input is an array of ``vec4``: each pyramid lookup's ``G`` chunks
  (per level for ``cat``), then the directions. The columns of the first
  layer's weights are permuted to that padded order (zero columns in the
  padding), hidden widths and outputs are padded to multiples of 4 with zero
  rows (a zero pre-activation stays 0 through ReLU and sine, and meets zero
  weights in the next layer). Weights are ``mat4`` blocks (4 outputs × 4
  inputs), held in uniform blocks of at most :data:`UBO_BYTES` bytes (WebGL2's
  guaranteed minimum); biases in one more block.
"""

from __future__ import annotations

import math

import numpy as np

from ...model import mlp
from ...model.config import ANGULAR_INPUTS

#: Width of the pyramid texture (a power of two: index -> texel by shift and mask).
TEXTURE_WIDTH = 2048
#: Rows the pyramid texture may have: WebGL2 guarantees 2048 texels per side.
TEXTURE_MAX_ROWS = 2048
#: Bytes of one uniform block: WebGL2 guarantees 16 KiB (MAX_UNIFORM_BLOCK_SIZE).
UBO_BYTES = 16384
#: Uniform blocks a fragment shader may use: WebGL2 guarantees 12.
MAX_BLOCKS = 12
MAT4_PER_BLOCK = UBO_BYTES // 64
VEC4_PER_BLOCK = UBO_BYTES // 16


#: The configuration fields this generator mirrors (``ModelConfig``'s). A weights
#: file with another field is refused: a switch the shader does not know would be
#: silently ignored, and the page would draw another function than the model's.
KNOWN_FIELDS = frozenset({"resolution", "levels", "channels", "pyramid_mode",
                          "activation", "hidden", "depth", "parallax", "omega0", "z_min",
                          "offset_scale", "seed", "angular", "visibility", "lobe",
                          "lobe_gain"})
ANGULAR = ("xy", "xyz", "half")


class ShaderError(ValueError):
    """A material the viewer cannot draw: beyond WebGL2's guaranteed limits, or of a
    configuration this generator does not mirror."""


def pyramid_mode(config: dict) -> str:
    """The pyramid mode (``interp`` / ``cat``) of a configuration record (a dict)."""
    return config["pyramid_mode"]


def visibility_module(config: dict) -> str | None:
    """``"visibility"`` (the module's name in a configuration record and its arrays), or
    None when the material has none."""
    return "visibility" if config.get("visibility") else None


#: Raw decoder outputs of the analytic lobe (``model/lobe.py``'s ``OUTPUTS``).
LOBE_OUTPUTS = 8


def _f(x: float) -> str:
    """A GLSL float literal of the float32 value of ``x`` (parses back to the same float32)."""
    v = float(np.float32(x))
    if not math.isfinite(v):
        raise ShaderError(f"non-finite constant {x!r}")
    s = repr(v)
    return s if ("." in s or "e" in s) else s + ".0"


def _chunks(n: int) -> int:
    return (n + 3) // 4


def level_sizes(config: dict) -> list[int]:
    return [max(1, int(config["resolution"]) >> k) for k in range(int(config["levels"]))]


def modules(config: dict) -> list[tuple[str, int, int]]:
    """``(name, direction inputs, outputs)`` of each pyramid + MLP module, in
    ``NeuralBTF.modules`` order."""
    n_dec, n_off = ANGULAR_INPUTS[config["angular"]]
    out = [("decoder", n_dec, 3 + (LOBE_OUTPUTS if config.get("lobe") else 0))]
    if config["parallax"]:
        out.append(("offset", n_off, 1))
    visibility = visibility_module(config)
    if visibility:
        out.append((visibility, 2, 1))
    return out


class Layout:
    """Where every float of a material lives in the texture and the uniform blocks."""

    def __init__(self, config: dict):
        self.config = config
        unknown = sorted(set(config) - KNOWN_FIELDS)
        if unknown:
            raise ShaderError(f"configuration fields {unknown} are unknown to the viewer's "
                              "shader generator")
        if config["angular"] not in ANGULAR:
            raise ShaderError(f"angular inputs {config['angular']!r} are unknown to the "
                              f"viewer's shader generator (it knows {ANGULAR})")
        self.mode = pyramid_mode(config)
        if self.mode not in ("interp", "cat"):
            raise ShaderError(f"unknown pyramid mode {self.mode!r}")
        if config["activation"] not in ("relu", "sine"):
            raise ShaderError(f"unknown activation {config['activation']!r}")
        self.sizes = level_sizes(config)
        self.channels = int(config["channels"])
        self.groups = _chunks(self.channels)
        self.hidden = int(config["hidden"])
        self.depth = int(config["depth"])
        self.modules = modules(config)
        # Pyramid texture: per module, per level, the texel offset (in vec4s).
        self.level_offsets = {}
        at = 0
        for name, _, _ in self.modules:
            offs = []
            for s in self.sizes:
                offs.append(at)
                at += s * s * self.groups
            self.level_offsets[name] = offs
        self.texels = at
        self.rows = max(1, -(-at // TEXTURE_WIDTH))
        if self.rows > TEXTURE_MAX_ROWS:
            raise ShaderError(f"the pyramids need {at:,} texels, more than a "
                              f"{TEXTURE_WIDTH}×{TEXTURE_MAX_ROWS} texture holds")
        # MLP layers: chunk counts, and where each layer's mat4 rows and biases sit.
        self.feature_chunks = self.groups * (len(self.sizes) if self.mode == "cat" else 1)
        self.layers = {}          # module -> [(in_chunks, out_chunks, n_in, n_out)]
        self.placement = {}       # module -> per layer: [(block, first row, rows, offset)]
        self.bias_offsets = {}    # module -> per layer: vec4 offset in the bias block
        blocks = [0]              # mat4s used in each weight block
        bias_at = 0
        for name, n_dirs, n_out in self.modules:
            n_in = self.channels * (len(self.sizes) if self.mode == "cat" else 1) + n_dirs
            dims = [(n_in, self.feature_chunks + _chunks(n_dirs))]
            dims += [(self.hidden, _chunks(self.hidden))] * self.depth
            dims += [(n_out, _chunks(n_out))]
            layers, places, biases = [], [], []
            for (i, ci), (o, co) in zip(dims[:-1], dims[1:]):
                layers.append((ci, co, i, o))
                if ci > MAT4_PER_BLOCK:
                    raise ShaderError(f"{name} MLP: {i} inputs are more than a uniform "
                                      f"block of {UBO_BYTES} bytes holds per output")
                place, r = [], 0
                while r < co:
                    free = (MAT4_PER_BLOCK - blocks[-1]) // ci
                    if free == 0:
                        blocks.append(0)
                        continue
                    n = min(free, co - r)
                    place.append((len(blocks) - 1, r, n, blocks[-1]))
                    blocks[-1] += n * ci
                    r += n
                places.append(place)
                biases.append(bias_at)
                bias_at += co
            self.layers[name], self.placement[name], self.bias_offsets[name] = (
                layers, places, biases)
        self.weight_blocks = blocks
        self.bias_vec4s = bias_at
        if bias_at > VEC4_PER_BLOCK:
            raise ShaderError(f"the MLP biases need {bias_at} vec4s, more than a uniform "
                              f"block of {UBO_BYTES} bytes holds")
        if len(blocks) + 1 > MAX_BLOCKS:
            raise ShaderError(f"the MLP weights need {len(blocks) + 1} uniform blocks of "
                              f"{UBO_BYTES} bytes; WebGL2 guarantees {MAX_BLOCKS}")

    def input_slots(self, name: str) -> list[int | None]:
        """For each float of a module's padded first-layer input, the model's input
        index there (None: padding)."""
        n_dirs = dict((m, d) for m, d, _ in self.modules)[name]
        C, G = self.channels, self.groups
        slots = []
        lookups = len(self.sizes) if self.mode == "cat" else 1
        for k in range(lookups):
            for lane in range(4 * G):
                slots.append(k * C + lane if lane < C else None)
        base = lookups * C
        for d in range(4 * _chunks(n_dirs)):
            slots.append(base + d if d < n_dirs else None)
        return slots


def network_arrays(layout: Layout, arrays: dict[str, np.ndarray]) -> dict:
    """The float32 data of the texture and the uniform blocks, from a weights file's
    arrays (:func:`neubtf_mi.model.weights.read`)."""
    tex = np.zeros((layout.rows * TEXTURE_WIDTH, 4), np.float32)
    G, C = layout.groups, layout.channels
    for name, _, _ in layout.modules:
        for k, s in enumerate(layout.sizes):
            level = np.asarray(arrays[f"{name}.pyramid.{k}"], np.float32).reshape(s * s, C)
            padded = np.zeros((s * s, 4 * G), np.float32)
            padded[:, :C] = level
            at = layout.level_offsets[name][k]
            tex[at:at + s * s * G] = padded.reshape(s * s * G, 4)
    blocks = [np.zeros((n, 4, 4), np.float32) for n in layout.weight_blocks]
    bias = np.zeros((max(1, layout.bias_vec4s), 4), np.float32)
    for name, _, _ in layout.modules:
        for j, (ci, co, n_in, n_out) in enumerate(layout.layers[name]):
            w = np.asarray(arrays[f"{name}.mlp.{j}.weight"], np.float32)
            b = np.asarray(arrays[f"{name}.mlp.{j}.bias"], np.float32)
            if w.shape != (n_out, n_in):
                raise ShaderError(f"{name}.mlp.{j}.weight has shape {w.shape}, "
                                  f"expected {(n_out, n_in)}")
            padded = np.zeros((4 * co, 4 * ci), np.float32)
            if j == 0:
                for col, src in enumerate(layout.input_slots(name)):
                    if src is not None:
                        padded[:n_out, col] = w[:, src]
            else:
                padded[:n_out, :n_in] = w
            for block, r0, n, off in layout.placement[name][j]:
                for r in range(r0, r0 + n):
                    for c in range(ci):
                        sub = padded[4 * r:4 * r + 4, 4 * c:4 * c + 4]
                        # GLSL's mat4 is column-major: column i = weights of input i.
                        blocks[block][off + (r - r0) * ci + c] = sub.T
            bo = layout.bias_offsets[name][j]
            flat = np.zeros(4 * co, np.float32)
            flat[:n_out] = b
            bias[bo:bo + co] = flat.reshape(co, 4)
    return {"texture": tex, "texture_size": (TEXTURE_WIDTH, layout.rows),
            "blocks": [blk.reshape(-1) for blk in blocks], "bias": bias.reshape(-1)}


# ----------------------------------------------------------------------------- GLSL

_SIN_COEFFS = ", ".join(_f(c) for c in mlp._SIN_TAYLOR)


def _common_glsl(layout: Layout) -> str:
    cfg = layout.config
    omega = float(cfg["omega0"])
    blocks = "\n".join(
        f"layout(std140) uniform NbW{b} {{ mat4 m[{n}]; }} nb_w{b};"
        for b, n in enumerate(layout.weight_blocks))
    return f"""
// ---- generated from the weights file's header: do not edit --------------------
uniform highp sampler2D nb_pyr;
{blocks}
layout(std140) uniform NbBias {{ vec4 v[{max(1, layout.bias_vec4s)}]; }} nb_bias;

vec4 nb_fetch(int i) {{
    return texelFetch(nb_pyr, ivec2(i & {TEXTURE_WIDTH - 1}, i >> {TEXTURE_WIDTH.bit_length() - 1}), 0);
}}

bool nb_finite(float x) {{ return !(isnan(x) || isinf(x)); }}

// pyramid.wrap_unit: x mod 1 in [0, 1]; non-finite -> 0.
float nb_wrap_unit(float x) {{
    float f = x - floor(x);
    return nb_finite(f) ? f : 0.0;
}}

// pyramid._wrap_index
int nb_wrap_index(int i, int size) {{
    i = i < 0 ? i + size : i;
    return i >= size ? i - size : i;
}}

// pyramid.bilinear: the four texels and weights of one level at (u, v) in [0, 1].
struct NbTaps {{ ivec4 at; vec4 w; }};
NbTaps nb_taps(int offset, int size, int groups, float u, float v) {{
    float sf = float(size);
    float x = u * sf - 0.5;
    float y = v * sf - 0.5;
    float x0 = floor(x);
    float y0 = floor(y);
    float fx = x - x0;
    float fy = y - y0;
    int ix0 = nb_wrap_index(int(x0), size);
    int iy0 = nb_wrap_index(int(y0), size);
    int ix1 = nb_wrap_index(ix0 + 1, size);
    int iy1 = nb_wrap_index(iy0 + 1, size);
    NbTaps t;
    t.w = vec4((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
    t.at = offset + groups * ivec4(iy0 * size + ix0, iy0 * size + ix1,
                                   iy1 * size + ix0, iy1 * size + ix1);
    return t;
}}
vec4 nb_gather(NbTaps t, int g) {{
    return nb_fetch(t.at.x + g) * t.w.x + (nb_fetch(t.at.y + g) * t.w.y
         + (nb_fetch(t.at.z + g) * t.w.z + nb_fetch(t.at.w + g) * t.w.w));
}}

// mlp.Sine: sin(omega0 x) as sin(2 pi u), u = t - round(t), t = omega0 x / (2 pi),
// by mlp._sin_two_pi_reduced's Taylor polynomial; non-finite -> 0.
const float NB_SIN[7] = float[7]({_SIN_COEFFS});
vec4 nb_sine(vec4 x) {{
    vec4 t = x * {_f(omega / mlp.TWO_PI)};
    vec4 u = t - roundEven(t);
    u = mix(u, sign(u) * 0.5 - u, greaterThan(abs(u), vec4(0.25)));
    vec4 a = {_f(mlp.TWO_PI)} * u;
    vec4 a2 = a * a;
    vec4 tail = vec4(NB_SIN[6]);
    tail = tail * a2 + NB_SIN[5];
    tail = tail * a2 + NB_SIN[4];
    tail = tail * a2 + NB_SIN[3];
    tail = tail * a2 + NB_SIN[2];
    tail = tail * a2 + NB_SIN[1];
    vec4 s = a * a2 * tail + a;
    bvec4 bad = bvec4(isnan(u.x) || isinf(u.x), isnan(u.y) || isinf(u.y),
                      isnan(u.z) || isinf(u.z), isnan(u.w) || isinf(u.w));
    return mix(s, vec4(0.0), bad);
}}
vec4 nb_relu(vec4 x) {{ return max(x, vec4(0.0)); }}
"""


def _features_glsl(layout: Layout, name: str) -> str:
    """``NeuralPyramid.sample`` of one module, into the first chunks of its MLP input."""
    n_chunks = layout.layers[name][0][0]
    G, L = layout.groups, len(layout.sizes)
    offs = layout.level_offsets[name]
    # Loops over the levels (tables of offsets and sizes), as the Dr.Jit code's
    # per-query level selection.
    head = (f"void nb_features_{name}(vec2 uv, float lod, inout vec4 x[{n_chunks}]) {{\n"
            f"    float u = nb_wrap_unit(uv.x), v = nb_wrap_unit(uv.y);\n"
            f"    float l = clamp(isnan(lod) ? 0.0 : lod, 0.0, {_f(L - 1)});\n"
            f"    NbTaps t;\n")
    body = []
    off_list = ", ".join(str(o) for o in offs)
    size_list = ", ".join(str(s) for s in layout.sizes)
    body.append(f"    const int OFF[{L}] = int[{L}]({off_list});\n"
                f"    const int SIZE[{L}] = int[{L}]({size_list});")
    if layout.mode == "cat":
        # level k weighs clip(k + 1 - lod, 0, 1): 1 at or coarser than lod, 0 finer.
        body.append(f"    for (int k = 0; k < {L}; k++) {{\n"
                    f"        float w = clamp(float(k + 1) - l, 0.0, 1.0);\n"
                    f"        t = nb_taps(OFF[k], SIZE[k], {G}, u, v);\n"
                    f"        for (int g = 0; g < {G}; g++)\n"
                    f"            x[k * {G} + g] = w > 0.0 ? nb_gather(t, g) * w : vec4(0.0);\n"
                    f"    }}")
    else:
        # trilinear: lerp of levels floor(l) and floor(l) + 1 (dr.lerp's two FMAs).
        body.append(f"    int k0 = int(floor(l));\n"
                    f"    int k1 = min(k0 + 1, {L - 1});\n"
                    f"    float f = l - float(k0);\n"
                    f"    NbTaps t1 = nb_taps(OFF[k1], SIZE[k1], {G}, u, v);\n"
                    f"    t = nb_taps(OFF[k0], SIZE[k0], {G}, u, v);")
        for g in range(G):
            body.append(f"    {{ vec4 a = nb_gather(t, {g}), b = nb_gather(t1, {g});\n"
                        f"      x[{g}] = b * f + (a - a * f); }}")
    return head + "\n".join(body) + "\n}\n"


def _mlp_glsl(layout: Layout, name: str) -> str:
    """``mlp.evaluate`` of one module: Linear, activation, ..., Linear."""
    layers = layout.layers[name]
    act = "nb_sine" if layout.config["activation"] == "sine" else "nb_relu"
    n_in, n_out = layers[0][0], layers[-1][1]
    lines = [f"void nb_mlp_{name}(in vec4 x0[{n_in}], out vec4 y[{n_out}]) {{"]
    for j, (ci, co, _, _) in enumerate(layers):
        last = j == len(layers) - 1
        src, dst = f"x{j}", ("y" if last else f"x{j + 1}")
        if not last:
            lines.append(f"    vec4 {dst}[{co}];")
        bo = layout.bias_offsets[name][j]
        # one loop per uniform block holding rows of this layer (at most
        # UBO_BYTES each): loops, not unrolled code, which a software renderer
        # (SwiftShader) compiles and runs slower.
        for block, r0, n, off in layout.placement[name][j]:
            lines.append(
                f"    for (int r = {r0}; r < {r0 + n}; r++) {{\n"
                f"        vec4 acc = nb_bias.v[{bo} + r];\n"
                f"        int base = {off} + (r - {r0}) * {ci};\n"
                f"        for (int c = 0; c < {ci}; c++) acc += nb_w{block}.m[base + c] * {src}[c];\n"
                f"        {dst}[r] = {'acc' if last else act + '(acc)'};\n"
                f"    }}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _direction_chunks(values: list[str]) -> list[str]:
    """GLSL vec4 expressions holding ``values`` (floats), padded with zeros."""
    values = values + ["0.0"] * (-len(values) % 4)
    return [f"vec4({', '.join(values[i:i + 4])})" for i in range(0, len(values), 4)]


def _btf_glsl(layout: Layout) -> str:
    cfg = layout.config
    F = layout.feature_chunks
    angular = cfg["angular"]
    out = []
    names = [m for m, _, _ in layout.modules]
    if "offset" in names:
        view = ["wo.x", "wo.y", "wo.z"] if angular == "xyz" else ["wo.x", "wo.y"]
        n = layout.layers["offset"][0][0]
        fill = "\n".join(f"    x[{F + i}] = {e};" for i, e in enumerate(_direction_chunks(view)))
        out.append(f"""
// NeuralBTF.lookup_uv: uv' = uv + offset_scale d wo.xy / max(wo.z, z_min).
vec2 nb_lookup_uv(vec2 uv, vec3 wo, float lod, bool parallax) {{
    if (!parallax) return uv;
    uv = vec2(nb_wrap_unit(uv.x), nb_wrap_unit(uv.y));
    vec4 x[{n}];
    nb_features_offset(uv, lod, x);
{fill}
    vec4 y[1];
    nb_mlp_offset(x, y);
    float s = {_f(cfg["offset_scale"])} * y[0].x / max(wo.z, {_f(cfg["z_min"])});
    return vec2(s * wo.x + uv.x, s * wo.y + uv.y);
}}
""")
    else:
        out.append("vec2 nb_lookup_uv(vec2 uv, vec3 wo, float lod, bool parallax) { return uv; }\n")
    pair = (["wi.x", "wi.y", "wi.z", "wo.x", "wo.y", "wo.z"] if angular == "xyz"
            else ["wi.x", "wi.y", "wo.x", "wo.y"] + (["h.x", "h.y"] if angular == "half" else []))
    n = layout.layers["decoder"][0][0]
    fill = "\n".join(f"    x[{F + i}] = {e};" for i, e in enumerate(_direction_chunks(pair)))
    half = "    vec3 h = normalize(wi + wo);\n" if angular == "half" else ""
    shadow = ""
    vis = visibility_module(cfg)
    if vis:
        ns = layout.layers[vis][0][0]
        sfill = "\n".join(f"    xs[{F + i}] = {e};"
                          for i, e in enumerate(_direction_chunks(["wi.x", "wi.y"])))
        shadow = f"""    vec4 xs[{ns}];
    nb_features_{vis}(at, lod, xs);
{sfill}
    vec4 ys[1];
    nb_mlp_{vis}(xs, ys);
    rho *= 1.0 / (1.0 + exp(-ys[0].x));
"""
    n_out = layout.layers["decoder"][-1][1]
    lobe = ""
    if cfg.get("lobe"):
        # the decoder's outputs 3.. are lobe.reflectance's raw values, its logits
        # (from lobe.LOGITS on) times ModelConfig.lobe_gain, as NeuralBTF._rho has them
        from ...model import lobe as analytic
        g = _f(cfg.get("lobe_gain", 1.0))
        raw = [f"y[{k // 4}].{'xyzw'[k % 4]}" for k in range(3, 3 + analytic.OUTPUTS)]
        raw = raw[:analytic.LOGITS] + [f"{g} * {r}" for r in raw[analytic.LOGITS:]]
        lobe = (f"    rho += nb_lobe({', '.join(raw[:3])}, vec3({', '.join(raw[3:6])}), "
                f"{', '.join(raw[6:])}, wi, wo);\n")
    out.append(f"""
// NeuralBTF._rho: the decoder at uv' (times the visibility module's sigmoid).
vec3 nb_rho(vec2 uv, vec3 wi, vec3 wo, float lod, bool parallax) {{
    vec2 at = nb_lookup_uv(uv, wo, lod, parallax);
    vec4 x[{n}];
    nb_features_decoder(at, lod, x);
{half}{fill}
    vec4 y[{n_out}];
    nb_mlp_decoder(x, y);
    vec3 rho = y[0].xyz;
{lobe}{shadow}    return rho;
}}

// NeuralBTF.eval: unit directions, 0 below the horizon, rho >= 0 and finite, times cos.
vec3 nb_btf(vec2 uv, vec3 wi, vec3 wo, float lod, bool parallax) {{
    float ni = dot(wi, wi), no = dot(wo, wo);
    if (!(nb_finite(ni) && ni > 1e-30 && nb_finite(no) && no > 1e-30)) return vec3(0.0);
    wi *= inversesqrt(ni);
    wo *= inversesqrt(no);
    if (!(wi.z > 0.0 && wo.z > 0.0)) return vec3(0.0);
    vec3 rho = nb_rho(uv, wi, wo, lod, parallax);
    rho = vec3(nb_finite(rho.x) ? max(rho.x, 0.0) : 0.0, nb_finite(rho.y) ? max(rho.y, 0.0) : 0.0,
               nb_finite(rho.z) ? max(rho.z, 0.0) : 0.0);
    return rho * wi.z;
}}

// The uv where the decoder is looked up (for the offset display and checks).
vec2 nb_uv_prime(vec2 uv, vec3 wo, float lod, bool parallax) {{
    float no = dot(wo, wo);
    if (!(nb_finite(no) && no > 1e-30)) return uv;
    return nb_lookup_uv(uv, wo * inversesqrt(no), lod, parallax);
}}
""")
    return "".join(out)


def _lobe_glsl() -> str:
    """``lobe.reflectance``: configuration 5's GGX lobe in a learned shading frame."""
    from ...model import lobe
    if lobe.OUTPUTS != LOBE_OUTPUTS:
        raise ShaderError(f"the analytic lobe has {lobe.OUTPUTS} outputs; the viewer's "
                          f"shader reads {LOBE_OUTPUTS}")
    return f"""
// lobe.smith_g1, lobe.fresnel_dielectric, lobe.ggx, lobe.reflectance
float nb_fresnel_dielectric(float c, float eta) {{
    float ct = sqrt(max(1.0 - (1.0 - c * c) / (eta * eta), 0.0));
    float rs = (c - eta * ct) / (c + eta * ct);
    float rp = (eta * c - ct) / (eta * c + ct);
    return 0.5 * (rs * rs + rp * rp);
}}
float nb_smith_g1(float c, float alpha2) {{
    float c2 = max(c * c, {_f(lobe.COS_EPS * lobe.COS_EPS)});
    return 2.0 / (1.0 + sqrt(1.0 + alpha2 * (1.0 - c2) / c2));
}}
vec3 nb_lobe(float tx, float ty, float a, vec3 tint, float w, float e, vec3 wi, vec3 wo) {{
    vec3 n = normalize(vec3(tx, ty, 1.0));
    float alpha = {_f(lobe.ALPHA_MIN)} + {_f(1.0 - lobe.ALPHA_MIN)} * (1.0 / (1.0 + exp(-a)));
    float alpha2 = alpha * alpha;
    vec3 h = normalize(wi + wo);
    float ci = dot(n, wi), co = dot(n, wo);
    float g2 = nb_smith_g1(ci, alpha2) * nb_smith_g1(co, alpha2);
    float ch = dot(n, h);
    float t = ch * ch * (alpha2 - 1.0) + 1.0;
    float d = alpha2 / ({_f(math.pi)} * t * t);
    float eta = 1.0 + {_f(lobe.ETA_SPAN)} * (1.0 / (1.0 + exp(-e)));
    float coat = (1.0 / (1.0 + exp(-w))) * nb_fresnel_dielectric(clamp(dot(h, wi), 0.0, 1.0), eta);
    float scale = d * g2 / (4.0 * max(co, {_f(lobe.COS_EPS)}) * max(wi.z, {_f(lobe.KAPPA)} * ci));
    if (!(ci > {_f(lobe.COS_EPS)} && co > {_f(lobe.COS_EPS)})) scale = 0.0;
    vec3 k = 1.0 / (1.0 + exp(-tint));
    return ((1.0 - k) * coat + k) * scale;
}}
"""


def network_glsl(layout: Layout) -> str:
    """The GLSL of one material's networks: ``nb_btf(uv, wi, wo, lod, parallax)`` and
    the functions it calls (module doc)."""
    parts = [_common_glsl(layout)]
    if layout.config.get("lobe"):
        parts.append(_lobe_glsl())
    for name, _, _ in layout.modules:
        parts.append(_features_glsl(layout, name))
        parts.append(_mlp_glsl(layout, name))
    parts.append(_btf_glsl(layout))
    return "\n".join(parts)
