#version 450
#extension GL_GOOGLE_include_directive : require
// Writes, per hemicube pixel: polygon ID + 1, the receiving node's position and level (picked
// by the hardware's implicit mip selection in the ONE shared ID texture, clamped to the
// polygon's own depth), and the analytic form factor from the node's centre to the shooter.

layout(constant_id = 0) const uint ACOS_MODE = 0; // 0 exact (atan2), 1 the paper's table

layout(push_constant) uniform Push {
    mat4 view_proj;
    vec4 shooter[4];
} pc;

layout(set = 0, binding = 0) uniform usampler2D id_texture;

struct Poly {
    vec4 corner[4]; // xyz relative to the scene centre
    vec4 normal;    // xyz unit normal, w = the polygon's depth (finest level)
};
layout(std430, set = 0, binding = 1) readonly buffer AcosTable { float acos_scale; uint acos_entries[]; };
// The polygons' records as five RGBA32F texels each: a texel fetch is gathered in vector code
// on lavapipe, where a storage-buffer read per lane cost about 40 % of this pass.
layout(set = 0, binding = 2) uniform samplerBuffer poly_texels;

layout(location = 0) in vec3 in_pos;
layout(location = 1) flat in uint in_poly;
layout(location = 0) out vec4 out_id;

#include "acos_table.glsl"
#include "formfactor.glsl"
#include "param.glsl"

void main() {
    int r = 5 * int(in_poly);
    Poly q = Poly(vec4[4](texelFetch(poly_texels, r), texelFetch(poly_texels, r + 1),
                          texelFetch(poly_texels, r + 2), texelFetch(poly_texels, r + 3)),
                  texelFetch(poly_texels, r + 4));
    vec3 n = q.normal.xyz;
    vec2 uv = inverse_bilinear(in_pos, q.corner[0].xyz, q.corner[1].xyz, q.corner[2].xyz, q.corner[3].xyz, n);
    // The hardware's mip choice from the parameter's screen-space derivatives. They are taken
    // here, in uniform control flow, and passed explicitly: with implicit-LOD texture() the
    // optimiser may sink the sample past the branch below, leaving the derivatives undefined
    // (seen on lavapipe as 2x2 blocks linked at level 0 along a quad's diagonal). They come from
    // the position's derivatives by the chain rule, not from dFdx(uv): where a 2x2 quad
    // straddles two primitives the helper lanes' uv is NaN on lavapipe (see param.glsl), and a
    // NaN LOD picked level 0 along every polygon edge and across every 1-2 pixel sliver.
    vec2 grad_x = parameter_delta(dFdx(in_pos), q.corner[0].xyz, q.corner[1].xyz, q.corner[2].xyz, q.corner[3].xyz, n, uv);
    vec2 grad_y = parameter_delta(dFdy(in_pos), q.corner[0].xyz, q.corner[1].xyz, q.corner[2].xyz, q.corner[3].xyz, n, uv);
    uint texel = textureGrad(id_texture, uv, grad_x, grad_y).r;
    vec3 centre_s = vec3(pc.shooter[1].w, pc.shooter[2].w, pc.shooter[3].w);
    // A back face occludes but receives nothing: written as 0 at the end, with no early return.
    bool front = dot(n, centre_s - in_pos) > 0.0;
    uint level = texel >> 26;
    uint x = texel & 0x1FFFu;
    uint y = (texel >> 13) & 0x1FFFu;
    uint depth = uint(q.normal.w);
    if (level > depth) {
        x >>= (level - depth);
        y >>= (level - depth);
        level = depth;
    }
    vec2 node_uv = (vec2(float(x), float(y)) + 0.5) / float(1u << level);
    vec3 centre = bilinear(q.corner[0].xyz, q.corner[1].xyz, q.corner[2].xyz, q.corner[3].xyz, node_uv);
    float f = ff_point_polygon_rel(centre_s - centre, n, pc.shooter[0].xyz, pc.shooter[1].xyz,
                                   pc.shooter[2].xyz, pc.shooter[3].xyz, ACOS_MODE == 1u);
    out_id = front ? vec4(float(in_poly + 1u), float((y << level) + x), float(level), f) : vec4(0.0);
}
