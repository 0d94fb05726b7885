// The polygon's bilinear parameterisation, shared by hemicube.frag and view.frag:
// P(0,0)=c0, P(1,0)=c1, P(1,1)=c2, P(0,1)=c3 (c3 == c2 for a triangle), the corners in the order
// of the scene's polygons. The forward map's f64 twin is `crate::scene::bilinear`.

float cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }

// Parameter (u, v) of p on the bilinear patch, in 2D coordinates of the polygon's plane (normal
// n) scaled by 1/|c1 - c0|.
vec2 inverse_bilinear(vec3 p, vec3 c0, vec3 c1, vec3 c2, vec3 c3, vec3 n) {
    vec3 e1 = c1 - c0;
    float len = length(e1);
    e1 /= len;
    vec3 e2 = cross(n, e1);
    float s = 1.0 / len;
    vec2 b = vec2(dot(c1 - c0, e1), dot(c1 - c0, e2)) * s;
    vec2 c = vec2(dot(c2 - c0, e1), dot(c2 - c0, e2)) * s;
    vec2 d = vec2(dot(c3 - c0, e1), dot(c3 - c0, e2)) * s;
    vec2 h = vec2(dot(p - c0, e1), dot(p - c0, e2)) * s;
    vec2 e = b;
    vec2 f = d;
    vec2 g = c - b - d;
    float k2 = cross2(g, f);
    float k1 = cross2(e, f) + cross2(h, g);
    float k0 = cross2(h, e);
    float v;
    if (abs(k2) <= 1e-6 * abs(k1)) {
        v = -k0 / k1; // a parallelogram: the map is affine
    } else {
        float w = sqrt(max(k1 * k1 - 4.0 * k0 * k2, 0.0));
        float q = -0.5 * (k1 + (k1 >= 0.0 ? w : -w));
        float v1 = k0 / q;
        v = (v1 >= -0.5 && v1 <= 1.5) ? v1 : q / k2;
    }
    float den = e.x + g.x * v;
    den = abs(den) < 1e-12 ? 1e-12 : den;
    float u = (h.x - f.x * v) / den;
    return vec2(u, v);
}

// The parameter's change for a displacement dp in the plane (normal n), by the chain rule:
// dp = a dP/du + b dP/dv at uv, solved with cross products against n. Screen-space parameter
// gradients come from this and the (always well-defined) position gradients: lanes of a 2x2
// quad that lie outside the primitive may read the polygon buffer as zeros (lavapipe masks
// their loads), so inverse_bilinear() there is NaN and dFdx(uv) with it.
vec2 parameter_delta(vec3 dp, vec3 c0, vec3 c1, vec3 c2, vec3 c3, vec3 n, vec2 uv) {
    vec3 pu = mix(c1 - c0, c2 - c3, uv.y);
    vec3 pv = mix(c3 - c0, c2 - c1, uv.x);
    float det = dot(cross(pu, pv), n);
    det = abs(det) < 1e-30 ? 1e-30 : det;
    return vec2(dot(cross(dp, pv), n), dot(cross(pu, dp), n)) / det;
}

// P(u, v).
vec3 bilinear(vec3 c0, vec3 c1, vec3 c2, vec3 c3, vec2 uv) {
    return mix(mix(c0, c1, uv.x), mix(c3, c2, uv.x), uv.y);
}
