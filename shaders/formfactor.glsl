// Analytic differential-area-to-polygon form factor (docs/method.md, section 1.5): the GLSL twin of
// src/radiosity/formfactor.rs, which holds the f64 version, the tests and the reasoning behind
// each guard. Keep the two in step: same names, same structure, same conventions.
//
// Include file: no #version, no bindings, no main. Needs `float ff_acos_table(float cosine)`
// defined by the including shader BEFORE the #include; it must mirror AcosTable::acos in Rust:
//   t = |cosine|^4 (clamped |cosine| <= 1); position t * 2047; linearly interpolate the two
//   entries around it; angle = value * (pi/2) / 65535 (an R16_UNORM texel times pi/2);
//   for cosine < 0 return pi - angle.
//
// Conventions: corners counter-clockwise seen from the polygon's front; the result is signed,
// > 0 when the front faces the receiver, < 0 when the back does (callers clamp). The part below
// the receiver's tangent plane is clipped away. A receiver on an edge gets the limit approached
// from the polygon's front within the tangent plane (0.5 on a unit wall's foot); at a vertex the
// two edges meeting there count 0.
//
// Clipping is streamed (Sutherland-Hodgman, each clipped vertex summed with the one before as it
// is produced), as in Rust: no dynamically indexed clipped-vertex array, so nothing spills out of
// registers.

const float FF_PI = 3.14159265358979;
const float FF_INV_2PI = 0.159154943091895;
// Rust: ON_EDGE_SINE = 1e-12 in f64. In f32 the rounding of R x R' for a receiver on an edge is a
// few 1e-7 relative, so the threshold is 1e-6.
const float FF_ON_EDGE_SINE = 1e-6;

// Twin of Walk: the streaming clip-and-sum state.
struct FfWalk {
    vec3 first;
    vec3 prev;
    int count;
    float sum;
};

// F(dA at x, normal n -> the shooter quad), p3 may equal p2 (triangle), given by its corners'
// offsets o0..o3 from its centre and `to_centre` = centre - x. Stable formulation as in Rust
// (twin of polygon_sum, edge_term, Walk), with the same horizon clipping and edge limit;
// use_table selects the acos-table angles, via `float ff_acos_table(float cosine)` that the
// INCLUDING shader defines before the #include. The walk carries offsets, and each edge's cross product is taken
// as R_a x (o_b - o_a): for a shooter much smaller than its distance, R_a x R_b would cancel
// in f32 (two vectors ~d long whose cross is ~d * edge), while the offsets keep the edge exact.
// The Rust twin (f64) keeps R_a x R_b, which is the same vector. A receiver on an edge (after
// clipping the edge lies in the tangent plane) gets +-pi from it, the sign from the side the
// polygon's front is on, 0 for a polygon lying in the tangent plane; zero-length edges, a vertex
// on the receiver, or both ends seen in one direction give 0.
float ff_edge_term_rel(vec3 to_centre, vec3 oa, vec3 ob, vec3 n, vec3 front, bool use_table) {
    vec3 a = to_centre + oa;
    vec3 b = to_centre + ob;
    vec3 c = cross(a, ob - oa);
    float c_len = length(c);
    float d = dot(a, b);
    float r_lens = length(a) * length(b);
    if (d < 0.0 && c_len <= FF_ON_EDGE_SINE * r_lens) {
        return FF_PI * sign(dot(front, cross(n, ob - oa)));
    }
    if (c_len == 0.0) {
        return 0.0;
    }
    float angle = use_table ? ff_acos_table(clamp(d / r_lens, -1.0, 1.0)) : atan(c_len, d);
    return dot(n, c) * angle / c_len;
}

void ff_emit_rel(inout FfWalk w, vec3 to_centre, vec3 o, vec3 n, vec3 front, bool use_table) {
    if (w.count == 0) {
        w.first = o;
    } else {
        w.sum += ff_edge_term_rel(to_centre, w.prev, o, n, front, use_table);
    }
    w.prev = o;
    w.count += 1;
}

void ff_clip_edge_rel(inout FfWalk w, vec3 to_centre, vec3 oa, vec3 ob, vec3 n, vec3 front, bool use_table) {
    float ha = dot(to_centre + oa, n);
    float hb = dot(to_centre + ob, n);
    if (ha >= 0.0) {
        ff_emit_rel(w, to_centre, oa, n, front, use_table);
    }
    if ((ha >= 0.0) != (hb >= 0.0)) {
        ff_emit_rel(w, to_centre, oa + (ob - oa) * (ha / (ha - hb)), n, front, use_table);
    }
}

float ff_point_polygon_rel(vec3 to_centre, vec3 n, vec3 o0, vec3 o1, vec3 o2, vec3 o3, bool use_table) {
    // The quad's Newell normal (twice its vector area; also right for o3 == o2); only its
    // direction is used.
    vec3 front = cross(o2 - o0, o3 - o1);
    FfWalk w = FfWalk(vec3(0.0), vec3(0.0), 0, 0.0);
    ff_clip_edge_rel(w, to_centre, o0, o1, n, front, use_table);
    ff_clip_edge_rel(w, to_centre, o1, o2, n, front, use_table);
    ff_clip_edge_rel(w, to_centre, o2, o3, n, front, use_table);
    ff_clip_edge_rel(w, to_centre, o3, o0, n, front, use_table);
    if (w.count > 1) {
        w.sum += ff_edge_term_rel(to_centre, w.prev, w.first, n, front, use_table);
    }
    // With R_g x R_g+1 a front-facing polygon's edges wind clockwise around n: negate.
    return -w.sum * FF_INV_2PI;
}
