#version 450
#extension GL_GOOGLE_include_directive : require
// Writes, per hemicube pixel: polygon ID + 1, the receiving node's position and level (picked
// by the hardware's implicit mip selection in the ONE shared ID texture, clamped to the
// polygon's own depth), and the analytic form factor from the node's centre to the shooter.

layout(constant_id = 0) const uint ACOS_MODE = 0; // 0 exact (atan2), 1 the paper's table
layout(constant_id = 1) const int UNIT_BASE = 0;  // the first unit record's texel
layout(constant_id = 2) const float NEAR_RECEIVER = 0.0; // SolveSettings::near_receiver

layout(push_constant) uniform Push {
    mat4 view_proj;
    vec4 shooter[4];
} pc;

layout(set = 0, binding = 0) uniform usampler2D id_texture;

layout(std430, set = 0, binding = 1) readonly buffer AcosTable { float acos_scale; uint acos_entries[]; };
// The records as RGBA32F texels (a texel fetch is gathered in vector code on lavapipe, where a
// storage-buffer read per lane cost about 40 % of this pass): per polygon five, its corners and
// normal (xyz, w = its depth, the finest level), relative to the scene centre; from UNIT_BASE
// per draw unit six, its outline's corners and normal, then (first polygon, piece count, 1 if
// the pieces run along u else 0, 0).
layout(set = 0, binding = 2) uniform samplerBuffer poly_texels;

layout(location = 0) in vec3 in_pos;
layout(location = 1) flat in uint in_poly;
layout(location = 0) out vec4 out_id;

#include "acos_table.glsl"
#include "formfactor.glsl"
#include "param.glsl"

void main() {
    // The draw unit: a polygon, or a polygon the loader cut into `count` strips drawn whole.
    int r = UNIT_BASE + 6 * int(in_poly);
    vec3 c0 = texelFetch(poly_texels, r).xyz;
    vec3 c1 = texelFetch(poly_texels, r + 1).xyz;
    vec3 c2 = texelFetch(poly_texels, r + 2).xyz;
    vec3 c3 = texelFetch(poly_texels, r + 3).xyz;
    vec3 n = texelFetch(poly_texels, r + 4).xyz;
    vec4 pieces = texelFetch(poly_texels, r + 5);
    vec2 uv = inverse_bilinear(in_pos, c0, c1, c2, c3, n);
    // The hardware's mip choice from the parameter's screen-space derivatives. They are taken
    // here, in uniform control flow, and passed explicitly: with implicit-LOD texture() the
    // optimiser may sink the sample past the branch below, leaving the derivatives undefined
    // (seen on lavapipe as 2x2 blocks linked at level 0 along a quad's diagonal). They come from
    // the position's derivatives by the chain rule, not from dFdx(uv): where a 2x2 quad
    // straddles two primitives the helper lanes' uv is NaN on lavapipe (see param.glsl), and a
    // NaN LOD picked level 0 along every polygon edge and across every 1-2 pixel sliver.
    vec2 grad_x = parameter_delta(dFdx(in_pos), c0, c1, c2, c3, n, uv);
    vec2 grad_y = parameter_delta(dFdy(in_pos), c0, c1, c2, c3, n, uv);
    // The piece: strip k of `count` along the cut's direction, and the parameter inside it
    // (`count` times the unit's along the cut). An uncut polygon (count 1) keeps uv as is.
    float count = pieces.y;
    bool along_u = pieces.z > 0.5;
    float t = (along_u ? uv.x : uv.y) * count;
    float k = clamp(floor(t), 0.0, count - 1.0);
    vec2 stretch = along_u ? vec2(count, 1.0) : vec2(1.0, count);
    vec2 piece_uv = along_u ? vec2(t - k, uv.y) : vec2(uv.x, t - k);
    uint poly = uint(pieces.x) + uint(k);
    uint texel = textureGrad(id_texture, piece_uv, grad_x * stretch, grad_y * stretch).r;
    vec3 centre_s = vec3(pc.shooter[1].w, pc.shooter[2].w, pc.shooter[3].w);
    // A back face occludes but receives nothing: written as 0 at the end, with no early return.
    bool front = dot(n, centre_s - in_pos) > 0.0;
    uint level = texel >> 26;
    uint x = texel & 0x1FFFu;
    uint y = (texel >> 13) & 0x1FFFu;
    uint depth = uint(texelFetch(poly_texels, 5 * int(poly) + 4).w);
    if (level > depth) {
        x >>= (level - depth);
        y >>= (level - depth);
        level = depth;
    }
    // Near receivers finer: no node larger than NEAR_RECEIVER times its distance to the
    // shooter's centre (a finer node of the same piece, holding this pixel's parameter), down
    // to the polygon's depth; 0 keeps the mip selection's node.
    if (NEAR_RECEIVER > 0.0 && level < depth) {
        vec2 extent = vec2(length(c1 - c0), length(c3 - c0)) / stretch;
        float need = ceil(log2(max(extent.x, extent.y) / (NEAR_RECEIVER * length(centre_s - in_pos))));
        if (need > float(level)) {
            uint finer = uint(min(need, float(depth))); // need may be +inf at distance 0
            float n_side = float(1u << finer);
            x = uint(clamp(floor(piece_uv.x * n_side), 0.0, n_side - 1.0));
            y = uint(clamp(floor(piece_uv.y * n_side), 0.0, n_side - 1.0));
            level = finer;
        }
    }
    // The node's centre in the piece, then in the unit's parameter square.
    vec2 node_uv = (vec2(float(x), float(y)) + 0.5) / float(1u << level);
    node_uv = along_u ? vec2((k + node_uv.x) / count, node_uv.y) : vec2(node_uv.x, (k + node_uv.y) / count);
    vec3 centre = bilinear(c0, c1, c2, c3, node_uv);
    float f = ff_point_polygon_rel(centre_s - centre, n, pc.shooter[0].xyz, pc.shooter[1].xyz,
                                   pc.shooter[2].xyz, pc.shooter[3].xyz, ACOS_MODE == 1u);
    out_id = front ? vec4(float(poly + 1u), float((y << level) + x), float(level), f) : vec4(0.0);
}
