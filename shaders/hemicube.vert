#version 450
// Hemicube pass, one draw per face: positions are relative to the scene's centre (f32 keeps
// relative precision at any scale); the shooter's plane clips everything behind it, including
// the shooter itself and anything coplanar with it. The same shader feeds the depth-only
// pre-pass and the EQUAL colour pass after it: `invariant` makes both compute bit-identical
// positions, so each visible fragment's depth equals the one the pre-pass wrote.

layout(location = 0) in vec3 in_pos;
layout(location = 1) in uint in_poly;

layout(push_constant) uniform Push {
    mat4 view_proj;      // this face's world-to-clip (reversed-Z, infinite far plane)
    vec4 shooter[4];     // corners - centre; shooter[0].w = clip offset, shooter[1..3].w = centre
} pc;

layout(location = 0) out vec3 out_pos;
layout(location = 1) flat out uint out_poly;

out gl_PerVertex {
    vec4 gl_Position;
    float gl_ClipDistance[1];
};
invariant gl_Position;

void main() {
    vec3 centre = vec3(pc.shooter[1].w, pc.shooter[2].w, pc.shooter[3].w);
    vec3 normal = normalize(cross(pc.shooter[2].xyz - pc.shooter[0].xyz, pc.shooter[3].xyz - pc.shooter[1].xyz));
    gl_ClipDistance[0] = dot(in_pos - centre, normal) - pc.shooter[0].w;
    gl_Position = pc.view_proj * vec4(in_pos, 1.0);
    out_pos = in_pos;
    out_poly = in_poly;
}
