//! Decoder tests without a device: hand-painted read-backs ([`crate::radiosity::fake::Grid`])
//! over tiny scenes. Expected pixel-counted values are the exact form factors of the hemicube
//! regions painted (the delta form factors are their midpoint rule, within about 1e-4 at
//! R = 64); expected analytic values of fill-ins come from Howell's closed form B-3.

use super::*;
use crate::radiosity::fake::{pixel, Grid};
use crate::radiosity::formfactor::closed_form::element_to_corner_rectangle;
use crate::radiosity::hemicube::{pixel_of_direction, viewport};
use crate::radiosity::hierarchy::HierarchySettings;
use crate::scene::Polygon;
use glam::DVec3;
use std::ops::Range;

/// Hemicube resolution of every test read-back.
const R: u32 = 64;
const H: u32 = R / 2;

/// Relative tolerance of a pixel-counted value against the exact region form factor: the
/// midpoint rule's error at R = 64 is about 1.3e-4 over the whole hemicube (ORACLES), and of
/// the same order over the large regions painted here.
const PIXEL_TOL: f64 = 1e-3;

fn quad(c: [[f64; 3]; 4], rho: f64, e: f64, object: usize) -> Polygon {
    let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
    Polygon::new(&c, [rho; 3], [e; 3], object)
}

/// A unit emitter at z = 1 facing down, `E = 1`, black.
fn emitter() -> Polygon {
    quad(
        [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
        0.0,
        1.0,
        0,
    )
}

fn settings(patch_size: f64) -> HierarchySettings {
    HierarchySettings {
        patch_size,
        max_level: 10,
        shooter_size: 0.0,
        min_power_fraction: 1e-3,
        strong_fraction: 0.0,
        near_fraction: 0.0,
        leave_out: true,
        max_aspect: 0.0,
    }
}

struct Setup {
    scene: Scene,
    hierarchy: Hierarchy,
}

impl Setup {
    fn new(polygons: Vec<Polygon>, patch_size: f64) -> Setup {
        let names = (0..polygons.len()).map(|i| format!("o{i}")).collect();
        let scene = Scene::from_polygons("test", polygons, names);
        let hierarchy = Hierarchy::new(&scene, &settings(patch_size)).unwrap();
        Setup { scene, hierarchy }
    }

    /// Polygon 0: a unit emitter at z = 1 facing down; polygon 1: a unit receiver at z = 0
    /// facing up (u along x, v along y); polygon 2: a black square beside it, which neither
    /// emits nor reflects. Patch size 1/4: the squares get depth 2 (16 leaves of area 1/16),
    /// the black one only its root.
    fn parallel() -> Setup {
        let s = Setup::new(
            vec![
                emitter(),
                quad(
                    [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
                    0.5,
                    0.0,
                    1,
                ),
                quad(
                    [[2., 0., 0.], [3., 0., 0.], [3., 1., 0.], [2., 1., 0.]],
                    0.0,
                    0.0,
                    2,
                ),
            ],
            0.25,
        );
        assert_eq!(
            (
                s.hierarchy.depth(0),
                s.hierarchy.depth(1),
                s.hierarchy.depth(2)
            ),
            (2, 2, 0)
        );
        s
    }

    /// [`Setup::parallel`] with polygon 2 moved to a black square over `[lo, hi]^2` at
    /// z = 0.5, between the emitter and the receiver.
    fn parallel_under_black_square(lo: f64, hi: f64) -> Setup {
        let mut polygons = Setup::parallel().scene.polygons;
        polygons[2] = quad(
            [[lo, lo, 0.5], [hi, lo, 0.5], [hi, hi, 0.5], [lo, hi, 0.5]],
            0.0,
            0.0,
            2,
        );
        Setup::new(polygons, 0.25)
    }

    /// The shot of `node` of polygon `p`, as the solver builds it.
    fn shot(&self, p: usize, node: NodeId) -> Shot {
        let poly = &self.scene.polygons[p];
        let corners = node.corners(poly);
        Shot {
            polygon: p,
            node,
            corners,
            centre: 0.25 * (corners[0] + corners[1] + corners[2] + corners[3]),
            normal: poly.normal,
            tangent: poly.corners[1] - poly.corners[0],
            res: R,
            area: self.hierarchy.area(p, node),
        }
    }

    fn decode_with(
        &self,
        grid: &Grid,
        shot: &Shot,
        variant: Variant,
        occlusion: bool,
    ) -> (Vec<Link>, DecodeStats) {
        // The painted pictures are not projections of the scene, so a node's centre may fall
        // into another node's pixels: gaps off (their own test paints a true projection).
        self.decode_as(grid, shot, variant, occlusion, false, 0)
    }

    /// Decodes `grid` as `shot`'s read-back, gaps linked or not, links refined `refine` levels.
    fn decode_as(
        &self,
        grid: &Grid,
        shot: &Shot,
        variant: Variant,
        occlusion: bool,
        gaps: bool,
        refine: u8,
    ) -> (Vec<Link>, DecodeStats) {
        let mut decoder = Decoder::new(&self.hierarchy).unwrap();
        decoder.set_gaps(gaps);
        decoder.set_refine(refine);
        let mut links = Vec::new();
        let stats = decoder.decode_with(
            &grid.readback(),
            shot,
            &self.hierarchy,
            &self.scene,
            variant,
            occlusion,
            &mut links,
        );
        (links, stats)
    }

    /// Decodes `grid` as the emitter's (root) shot.
    fn decode(&self, grid: &Grid, variant: Variant) -> (Vec<Link>, DecodeStats) {
        self.decode_with(grid, &self.shot(0, NodeId::ROOT), variant, true)
    }
}

fn node(level: u8, x: u32, y: u32) -> NodeId {
    NodeId::new(level, x, y)
}

/// The link of `node` of polygon `p`; panics when there is none or more than one.
fn link(links: &[Link], p: usize, node: NodeId) -> Link {
    let found: Vec<&Link> = links
        .iter()
        .filter(|l| l.polygon == p && l.node == node)
        .collect();
    assert_eq!(found.len(), 1, "links to {p} {node:?} in {links:#?}");
    *found[0]
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

/// `F(dA at the origin facing +z -> the rectangle [s0, s1] x [t0, t1] at z = 1)`, exact, from
/// B-3 by superposing the four rectangles that meet above the origin (signed extents).
fn rectangle_ff(s0: f64, s1: f64, t0: f64, t1: f64) -> f64 {
    // The rectangle [0, a] x [0, b] with signed a, b: B-3 is odd in each extent.
    let corner = |a: f64, b: f64| {
        a.signum() * b.signum() * element_to_corner_rectangle(a.abs(), b.abs(), 1.0)
    };
    corner(s1, t1) - corner(s0, t1) - corner(s1, t0) + corner(s0, t0)
}

/// The exact form factor of the top face's pixel columns `x` and rows `y` (both within `0..R`):
/// pixel `i` spans `[2i/R - 1, 2(i+1)/R - 1]` of the face at distance 1. By symmetry the
/// direction of the rows does not matter.
fn top_ff(x: Range<u32>, y: Range<u32>) -> f64 {
    let c = |i: u32| 2.0 * f64::from(i) / f64::from(R) - 1.0;
    rectangle_ff(c(x.start), c(x.end), c(y.start), c(y.end))
}

/// A quarter of the top face, `[0, 1] x [0, 1]` at distance 1: B-3 directly.
fn quarter_ff() -> f64 {
    element_to_corner_rectangle(1.0, 1.0, 1.0)
}

/// `F(point under the unit emitter at height 1 -> emitter)`, (x, y) in the unit square:
/// four B-3 corner rectangles.
fn under_emitter_ff(x: f64, y: f64) -> f64 {
    let mut f = 0.0;
    for a in [x, 1.0 - x] {
        for b in [y, 1.0 - y] {
            f += element_to_corner_rectangle(a, b, 1.0);
        }
    }
    f
}

/// Top-face quadrants: columns and rows.
fn quadrant(q: usize) -> (Range<u32>, Range<u32>) {
    let (x, y) = (q % 2, q / 2);
    (
        x as u32 * H..(x as u32 + 1) * H,
        y as u32 * H..(y as u32 + 1) * H,
    )
}

#[test]
fn a_lone_node_gets_the_form_factor_of_its_pixels_scaled_by_the_areas() {
    let s = Setup::parallel();
    // The superposition agrees with the plain quarter (a check of the helper itself).
    assert!(close(top_ff(0..H, 0..H), quarter_ff(), 1e-12));
    let n = node(1, 1, 0);
    let mut grid = Grid::new(R);
    let (x, y) = quadrant(1);
    grid.fill(x, y, pixel(1, n, 0.3));
    // The shooter is the emitter's node (1, 0, 0), of area 1/4; the receiver's area is 1/4.
    let shot = s.shot(0, node(1, 0, 0));
    for variant in [Variant::Hemicube, Variant::Analytic] {
        let (links, stats) = s.decode_with(&grid, &shot, variant, true);
        assert_eq!(links.len(), 1);
        let l = link(&links, 1, n);
        let expected = quarter_ff() * 0.25 / 0.25;
        assert!(
            close(l.pixel_ff, expected, PIXEL_TOL),
            "{} vs {expected}",
            l.pixel_ff
        );
        assert_eq!(l.analytic_ff, f64::from(0.3f32));
        assert!(!l.fill_in && !l.partial);
        let chosen = if variant == Variant::Hemicube {
            l.pixel_ff
        } else {
            l.analytic_ff
        };
        assert_eq!(l.form_factor, chosen);
        assert_eq!(stats.pixels, (H * H) as usize);
        assert_eq!((stats.nodes_seen, stats.merged, stats.fill_ins), (1, 0, 0));
        assert_eq!((stats.invalid, stats.partial), (0, 0));
    }

    // The whole image is the whole hemisphere, whose form factor is 1 (Nusselt): a receiver's
    // root of area 1 seen in every pixel by the emitter's root of area 1.
    let mut grid = Grid::new(R);
    grid.fill_all(pixel(1, NodeId::ROOT, 0.5));
    let (links, _) = s.decode(&grid, Variant::Hemicube);
    assert!(close(
        link(&links, 1, NodeId::ROOT).pixel_ff,
        1.0,
        PIXEL_TOL
    ));

    // One side face: a rectangle of width 2 and height 1 standing on the horizon at distance 1,
    // exact value from the f64 twin. Its pixels are weighted by height, unlike the top face's.
    let side = point_to_polygon(
        DVec3::ZERO,
        DVec3::Z,
        &[
            DVec3::new(1.0, -1.0, 0.0),
            DVec3::new(1.0, -1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 0.0),
        ],
    )
    .abs();
    for face in 1..5 {
        let (x0, y0, w, h) = viewport(face, R);
        let mut grid = Grid::new(R);
        grid.fill(x0..x0 + w, y0..y0 + h, pixel(1, node(2, 3, 3), 0.5));
        let (links, _) = s.decode(&grid, Variant::Hemicube);
        let l = link(&links, 1, node(2, 3, 3));
        assert!(
            close(l.pixel_ff, side * 16.0, PIXEL_TOL),
            "face {face}: {}",
            l.pixel_ff
        );
    }
}

#[test]
fn finest_wins_and_the_coarse_nodes_pixels_fill_the_rest_of_its_area() {
    let s = Setup::parallel();
    // Node (1, 0, 0) in quadrant 0, its child (2, 0, 0) in quadrant 1.
    let (parent, child) = (node(1, 0, 0), node(2, 0, 0));
    let mut grid = Grid::new(R);
    let (x, y) = quadrant(0);
    grid.fill(x, y, pixel(1, parent, 0.2));
    let (x, y) = quadrant(1);
    grid.fill(x, y, pixel(1, child, 0.1));
    for variant in [Variant::Analytic, Variant::HybridClamp] {
        let (links, stats) = s.decode(&grid, variant);
        assert_eq!(links.len(), 4, "{links:#?}");
        assert_eq!((stats.nodes_seen, stats.merged, stats.fill_ins), (2, 1, 3));
        // The child keeps its own link, with its own pixels over its own area 1/16.
        let c = link(&links, 1, child);
        assert!(!c.fill_in);
        assert!(close(c.pixel_ff, quarter_ff() * 16.0, PIXEL_TOL));
        assert_eq!(c.analytic_ff, f64::from(0.1f32));
        // Its neighbours (2, 1, 0) and (2, 0, 1) lie under the seen parent: not partial.
        assert!(!c.partial);
        assert_eq!(c.form_factor, c.analytic_ff);
        // The parent is not linked itself: its pixels go to its three other children, over
        // their total area 3/16, each with the exact form factor at its own centre.
        assert!(links.iter().all(|l| l.node != parent));
        for (fx, fy) in [(1, 0), (0, 1), (1, 1)] {
            let f = link(&links, 1, node(2, fx, fy));
            assert!(f.fill_in);
            assert!(close(f.pixel_ff, quarter_ff() / (3.0 / 16.0), PIXEL_TOL));
            let centre = (f64::from(fx) * 0.25 + 0.125, f64::from(fy) * 0.25 + 0.125);
            let exact = under_emitter_ff(centre.0, centre.1);
            assert!(
                close(f.analytic_ff, exact, 1e-12),
                "{} vs {exact}",
                f.analytic_ff
            );
            if variant == Variant::Analytic {
                assert!(!f.partial);
                assert_eq!(f.form_factor, f.analytic_ff);
            } else {
                // The parent's neighbours (1, 1, 0) and (1, 0, 1) face the shooter and nothing
                // of them was seen: its fill-ins are partial, and clamped (here the analytic
                // value, about 0.2, is below the pixel-counted 0.74).
                assert!(f.partial);
                assert!(f.analytic_ff < f.pixel_ff);
                assert_eq!(f.form_factor, f.analytic_ff);
            }
        }
        // Conservation: the fill-ins carry the parent's pixels exactly.
        let carried: f64 = links
            .iter()
            .filter(|l| l.fill_in)
            .map(|l| l.pixel_ff * s.hierarchy.area(1, l.node))
            .sum();
        assert!(close(carried, quarter_ff(), PIXEL_TOL));
    }
}

#[test]
fn finest_wins_down_a_chain_and_around_a_distant_descendant() {
    let s = Setup::parallel();
    // A chain: the root (left half of the top face), (1, 0, 0) (quadrant 1) and (2, 0, 0)
    // (quadrant 3) all seen.
    let mut grid = Grid::new(R);
    grid.fill(0..H, 0..R, pixel(1, NodeId::ROOT, 0.3));
    let (x, y) = quadrant(1);
    grid.fill(x, y, pixel(1, node(1, 0, 0), 0.2));
    let (x, y) = quadrant(3);
    grid.fill(x, y, pixel(1, node(2, 0, 0), 0.1));
    let (links, stats) = s.decode(&grid, Variant::Hemicube);
    assert_eq!((stats.nodes_seen, stats.merged, stats.fill_ins), (3, 2, 6));
    assert_eq!(links.len(), 7);
    // By level: three fill-ins at level 1; three and the seen grandchild at level 2.
    assert_eq!(&stats.links_by_level[..4], &[0, 3, 4, 0]);
    assert_eq!(stats.links_by_level.iter().sum::<usize>(), links.len());
    // The root's pixels (two quarters) over the area 3/4 of its children other than (1, 0, 0).
    for (x, y) in [(1, 0), (0, 1), (1, 1)] {
        let l = link(&links, 1, node(1, x, y));
        assert!(l.fill_in);
        assert!(close(l.pixel_ff, 2.0 * quarter_ff() / 0.75, PIXEL_TOL));
    }
    // (1, 0, 0)'s pixels over the area 3/16 of its children other than (2, 0, 0).
    for (x, y) in [(1, 0), (0, 1), (1, 1)] {
        let l = link(&links, 1, node(2, x, y));
        assert!(l.fill_in);
        assert!(close(l.pixel_ff, quarter_ff() / (3.0 / 16.0), PIXEL_TOL));
    }
    let l = link(&links, 1, node(2, 0, 0));
    assert!(!l.fill_in && close(l.pixel_ff, quarter_ff() * 16.0, PIXEL_TOL));

    // The root and one grandchild (2, 3, 3): the fill-ins are the maximal nodes holding no
    // seen descendant, three at level 1 and three at level 2, over 3/4 + 3/16 = 15/16.
    let mut grid = Grid::new(R);
    grid.fill(0..H, 0..R, pixel(1, NodeId::ROOT, 0.3));
    let (x, y) = quadrant(1);
    grid.fill(x, y, pixel(1, node(2, 3, 3), 0.1));
    let (links, stats) = s.decode(&grid, Variant::Hemicube);
    assert_eq!((stats.nodes_seen, stats.merged, stats.fill_ins), (2, 1, 6));
    let mut fills: Vec<NodeId> = links.iter().filter(|l| l.fill_in).map(|l| l.node).collect();
    fills.sort();
    let mut expected = vec![
        node(1, 0, 0),
        node(1, 1, 0),
        node(1, 0, 1),
        node(2, 2, 2),
        node(2, 3, 2),
        node(2, 2, 3),
    ];
    expected.sort();
    assert_eq!(fills, expected);
    for l in links.iter().filter(|l| l.fill_in) {
        assert!(close(
            l.pixel_ff,
            2.0 * quarter_ff() / (15.0 / 16.0),
            PIXEL_TOL
        ));
    }
}

#[test]
fn ids_that_name_no_node_count_as_invalid_pixels() {
    let s = Setup::parallel();
    let mut grid = Grid::new(R);
    let bad = [
        // Polygon IDs past the last polygon (3 polygons: IDs 1 to 3).
        [4.0, 0.0, 0.0, 0.5],
        [1e6, 0.0, 0.0, 0.5],
        // Levels below the polygon's depth: 3 on a depth-2 square, 1 on the depth-0 one,
        // and one past the encoding's limit.
        [2.0, 0.0, 3.0, 0.5],
        [3.0, 0.0, 1.0, 0.5],
        [2.0, 0.0, 13.0, 0.5],
        // Positions outside their level: level 1 holds 4 nodes, level 2 holds 16.
        [2.0, 4.0, 1.0, 0.5],
        [2.0, 16.0, 2.0, 0.5],
    ];
    for (i, px) in bad.iter().enumerate() {
        // Each bad ID on two pixels in a row: counted per pixel, not per ID.
        grid.fill(2 * i as u32..2 * i as u32 + 2, 0..1, *px);
    }
    // A valid pixel after them, the last node of level 2, decodes as usual.
    grid.set(40, 0, pixel(1, node(2, 3, 3), 0.5));
    let (links, stats) = s.decode(&grid, Variant::Hemicube);
    assert_eq!(stats.invalid, 2 * bad.len());
    assert_eq!(stats.pixels, 2 * bad.len() + 1);
    assert_eq!(links.len(), 1);
    assert!(!link(&links, 1, node(2, 3, 3)).fill_in);
}

#[test]
fn non_integral_negative_and_nan_ids_count_as_invalid_pixels() {
    // A driver bug could write any float: none of these may alias a node (1.5 truncated to
    // polygon 0, level 0.5 to the root) or underflow (0.5 - 1 in usize).
    let s = Setup::parallel();
    let good = pixel(1, node(1, 1, 0), 0.5);
    let with = |channel: usize, v: f32| {
        let mut px = good;
        px[channel] = v;
        px
    };
    let mut bad = Vec::new();
    for v in [
        1.5,
        0.5,
        2.25,
        -1.0,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ] {
        bad.push(with(0, v));
    }
    for v in [0.5, 1.5, -1.0, f32::NAN, f32::INFINITY] {
        bad.push(with(1, v));
        bad.push(with(2, v));
    }
    let mut grid = Grid::new(R);
    for (i, &px) in bad.iter().enumerate() {
        grid.set(i as u32, 0, px);
    }
    // Negative zero is zero: no receiver, not a pixel at all.
    grid.set(R, 1, with(0, -0.0));
    let (links, stats) = s.decode(&grid, Variant::Hemicube);
    assert_eq!(links, Vec::new(), "aliased pixels linked");
    assert_eq!(stats.invalid, bad.len());
    assert_eq!(stats.pixels, bad.len());
    assert_eq!(stats.nodes_seen, 0);

    // Each bad pixel alone beside good ones: the good ones keep their value.
    for &px in &bad {
        let mut grid = Grid::new(R);
        let (x, y) = quadrant(1);
        grid.fill(x, y, good);
        grid.set(0, 0, px);
        let (links, stats) = s.decode(&grid, Variant::Hemicube);
        assert_eq!(stats.invalid, 1, "{px:?}");
        assert_eq!(links.len(), 1, "{px:?}");
        assert!(close(
            link(&links, 1, node(1, 1, 0)).pixel_ff,
            4.0 * quarter_ff(),
            PIXEL_TOL
        ));
    }
}

#[test]
fn a_negative_or_nan_analytic_value_counts_as_zero() {
    // Form factors are signed (the back of the shooter gives < 0); a link uses the physical
    // value, at least 0. NaN, a driver bug, must not reach the solution either.
    let s = Setup::parallel();
    for a in [-0.25, f32::NAN] {
        let mut grid = Grid::new(R);
        grid.fill_all(pixel(1, NodeId::ROOT, a));
        let (links, _) = s.decode(&grid, Variant::Analytic);
        let l = link(&links, 1, NodeId::ROOT);
        assert_eq!((l.analytic_ff, l.form_factor), (0.0, 0.0), "a = {a}");
    }
}

/// Paints the given level-1 and level-2 nodes of the receiver, one per 8 x 8 block of the top
/// face, and returns the links' `partial` flags by node.
fn partial_flags(s: &Setup, nodes: &[NodeId]) -> Vec<(NodeId, bool)> {
    let mut grid = Grid::new(R);
    for (i, &n) in nodes.iter().enumerate() {
        let (bx, by) = (8 * (i as u32 % 8), 8 * (i as u32 / 8));
        grid.fill(bx..bx + 8, by..by + 8, pixel(1, n, 0.5));
    }
    let (links, stats) = s.decode(&grid, Variant::Hybrid);
    assert_eq!(stats.partial, links.iter().filter(|l| l.partial).count());
    nodes
        .iter()
        .map(|&n| (n, link(&links, 1, n).partial))
        .collect()
}

#[test]
fn a_node_is_partial_when_a_facing_neighbour_was_untouched() {
    let s = Setup::parallel();
    // Every level-1 node seen: every neighbour touched, none partial.
    let all = [node(1, 0, 0), node(1, 1, 0), node(1, 0, 1), node(1, 1, 1)];
    for (n, p) in partial_flags(&s, &all) {
        assert!(!p, "{n:?}");
    }
    // Only the bottom row: each has an unseen neighbour above it.
    for (n, p) in partial_flags(&s, &all[..2]) {
        assert!(p, "{n:?}");
    }
    // A lone leaf in the middle: all four neighbours unseen.
    assert_eq!(
        partial_flags(&s, &[node(2, 1, 1)]),
        vec![(node(2, 1, 1), true)]
    );
    // Neighbours touched through a descendant: (1, 1, 0) holds the seen (2, 2, 0) and
    // (1, 0, 1) the seen (2, 0, 2), so (1, 0, 0) is not partial. (2, 2, 0) is: its neighbour
    // (2, 3, 0) was not seen, nor its ancestor (1, 1, 0) (covered by (2, 2, 0) is not seen).
    let flags = partial_flags(&s, &[node(1, 0, 0), node(2, 2, 0), node(2, 0, 2)]);
    assert_eq!(flags[0], (node(1, 0, 0), false));
    assert_eq!(flags[1], (node(2, 2, 0), true));
    // Neighbours touched through a seen ancestor: the root seen with its leaf (2, 0, 0), whose
    // neighbours (2, 1, 0) and (2, 0, 1) lie under the root. The root has no neighbours.
    let mut grid = Grid::new(R);
    grid.fill(0..H, 0..R, pixel(1, NodeId::ROOT, 0.5));
    grid.fill(H..R, 0..R, pixel(1, node(2, 0, 0), 0.5));
    let (links, stats) = s.decode(&grid, Variant::Hybrid);
    assert!(!link(&links, 1, node(2, 0, 0)).partial);
    assert!(links.iter().all(|l| !l.partial));
    assert_eq!(stats.partial, 0);
}

#[test]
fn a_neighbour_behind_the_shooter_does_not_make_a_node_partial() {
    // A unit emitter at z = 1 facing down (depth 0), and a wall 1 wide and 2 high in the plane
    // y = 2 facing -y (u along x, v along z; depth 1). The wall's upper nodes, centred at
    // z = 1.5, are behind the shooter's plane: they cannot be seen and do not count.
    let s = Setup::new(
        vec![
            emitter(),
            quad(
                [[0., 2., 0.], [1., 2., 0.], [1., 2., 2.], [0., 2., 2.]],
                0.5,
                0.0,
                1,
            ),
        ],
        1.0,
    );
    assert_eq!((s.hierarchy.depth(0), s.hierarchy.depth(1)), (0, 1));
    let lower = [node(1, 0, 0), node(1, 1, 0)];
    for (n, p) in partial_flags(&s, &lower) {
        assert!(!p, "{n:?}");
    }
    // One lower node alone: its lower neighbour faces the shooter and was not seen.
    assert_eq!(partial_flags(&s, &lower[..1]), vec![(lower[0], true)]);
}

#[test]
fn each_variant_chooses_its_form_factor_and_the_clamp_caps_partial_nodes() {
    let s = Setup::parallel();
    // Each node covers a top-face quadrant, so its pixel-counted value is 4 x B-3(1, 1, 1),
    // about 0.554 (shooter area 1, node area 1/4); the analytic values are set on both sides.
    let p = 4.0 * quarter_ff();
    let analytic = [0.25f32, 0.75, 0.25, 0.75];
    let nodes = [node(1, 0, 0), node(1, 1, 0), node(1, 0, 1), node(1, 1, 1)];
    let paint = |count: usize| {
        let mut grid = Grid::new(R);
        for q in 0..count {
            let (x, y) = quadrant(q);
            grid.fill(x, y, pixel(1, nodes[q], analytic[q]));
        }
        grid
    };
    // Two nodes: both partial (the row above is unseen). Four: none partial.
    for (count, partial) in [(2, true), (4, false)] {
        let grid = paint(count);
        for variant in Variant::ALL {
            let (links, stats) = s.decode(&grid, variant);
            assert_eq!(links.len(), count);
            let is_partial = partial && variant.needs_occlusion();
            assert_eq!(
                stats.partial,
                if is_partial { count } else { 0 },
                "{variant:?}"
            );
            for q in 0..count {
                let l = link(&links, 1, nodes[q]);
                let a = f64::from(analytic[q]);
                assert!(close(l.pixel_ff, p, PIXEL_TOL));
                assert_eq!(l.analytic_ff, a);
                assert_eq!(l.partial, is_partial, "{variant:?} {q}");
                let expected = match variant {
                    Variant::Hemicube => l.pixel_ff,
                    Variant::Analytic => a,
                    Variant::Hybrid if partial => l.pixel_ff,
                    // 0.25 < 0.554: the analytic value caps; 0.75 > 0.554: the pixels stand.
                    Variant::HybridClamp if partial => {
                        if a < p {
                            a
                        } else {
                            l.pixel_ff
                        }
                    }
                    Variant::Hybrid | Variant::HybridClamp => a,
                };
                assert_eq!(l.form_factor, expected, "{variant:?} {q}");
            }
        }
    }
    // Without the occlusion pass (a shot proven to see no occluder) nothing is partial and the
    // hybrids take the analytic value.
    let grid = paint(2);
    for variant in [Variant::Hybrid, Variant::HybridClamp] {
        let (links, stats) = s.decode_with(&grid, &s.shot(0, NodeId::ROOT), variant, false);
        assert_eq!(stats.partial, 0);
        for q in 0..2 {
            let l = link(&links, 1, nodes[q]);
            assert!(!l.partial);
            assert_eq!(l.form_factor, f64::from(analytic[q]));
        }
    }
}

#[test]
fn a_shot_forgets_the_nodes_of_the_shots_before_even_across_the_epoch_wrap() {
    let s = Setup::parallel();
    let shot = s.shot(0, NodeId::ROOT);
    let mut decoder = Decoder::new(&s.hierarchy).unwrap();
    let mut links = Vec::new();
    let mut run = |decoder: &mut Decoder, grid: &Grid| {
        let stats = decoder.decode(
            &grid.readback(),
            &shot,
            &s.hierarchy,
            &s.scene,
            Variant::Hemicube,
            &mut links,
        );
        (links.clone(), stats)
    };
    // Shot 1 sees the leaf (2, 0, 0): it covers (1, 0, 0).
    let mut first = Grid::new(R);
    first.fill_all(pixel(1, node(2, 0, 0), 0.5));
    // Shot 2 sees (1, 0, 0) alone: a plain link, not split by shot 1's leaf.
    let mut second = Grid::new(R);
    let (x, y) = quadrant(0);
    second.fill(x, y, pixel(1, node(1, 0, 0), 0.5));
    let check = |(links, stats): (Vec<Link>, DecodeStats)| {
        assert_eq!((stats.merged, stats.fill_ins), (0, 0));
        assert_eq!(links.len(), 1);
        let l = link(&links, 1, node(1, 0, 0));
        assert!(close(l.pixel_ff, 4.0 * quarter_ff(), PIXEL_TOL));
    };
    run(&mut decoder, &first);
    check(run(&mut decoder, &second));
    // Again with the epoch about to wrap: stamps from the first epoch must not look current
    // after it (the first shot above left (1, 0, 0) covered at epoch 1).
    let mut decoder = Decoder::new(&s.hierarchy).unwrap();
    run(&mut decoder, &first);
    assert_eq!(decoder.epoch, 1);
    decoder.epoch = u32::MAX;
    check(run(&mut decoder, &second));
    assert_eq!(decoder.epoch, 1);
}

/// The emitter's root shot of the receiver (polygon 1) as a rasteriser would see it: a fine
/// grid of points on the receiver, each painting the pixel its direction falls in with the
/// level-2 node that holds it, except that the points of `hidden` paint `instead` (its
/// neighbour's pixel, as when the node falls between pixel centres, or another polygon's).
fn projected_receiver(s: &Setup, hidden: NodeId, instead: [f32; 4]) -> Grid {
    paint_receiver(&s.shot(0, NodeId::ROOT), |p| {
        let leaf = node(2, (p.x * 4.0) as u32, (p.y * 4.0) as u32);
        if leaf == hidden {
            instead
        } else {
            pixel(1, leaf, under_emitter_ff(p.x, p.y) as f32)
        }
    })
}

/// `shot`'s read-back of the unit receiver at z = 0 (polygon 1) as a rasteriser would see it:
/// a 256 x 256 grid of points on it, each painting the pixel its direction falls in with
/// `paint(point)`.
fn paint_receiver(shot: &Shot, paint: impl Fn(DVec3) -> [f32; 4]) -> Grid {
    let mut grid = Grid::new(R);
    let n = 256;
    for j in 0..n {
        for i in 0..n {
            let (u, v) = ((i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64);
            let p = DVec3::new(u, v, 0.0);
            if let Some((x, y)) = pixel_of_direction(shot, p - shot.centre) {
                grid.set(x, y, paint(p));
            }
        }
    }
    grid
}

#[test]
fn a_visible_node_between_pixel_centres_is_linked_with_its_analytic_value() {
    let s = Setup::parallel();
    let gap = node(2, 1, 1);
    // Its area shows its neighbour (2, 2, 1): no pixel centre fell on it.
    let grid = projected_receiver(&s, gap, pixel(1, node(2, 2, 1), 0.1));
    let shot = s.shot(0, NodeId::ROOT);
    let decode = |gaps: bool, variant: Variant| {
        let mut decoder = Decoder::new(&s.hierarchy).unwrap();
        decoder.set_gaps(gaps);
        let mut links = Vec::new();
        let stats = decoder.decode_with(
            &grid.readback(),
            &shot,
            &s.hierarchy,
            &s.scene,
            variant,
            true,
            &mut links,
        );
        (links, stats)
    };
    for variant in [Variant::Analytic, Variant::Hybrid, Variant::HybridClamp] {
        let (links, stats) = decode(true, variant);
        assert_eq!(links.len(), 16, "{variant:?}");
        let l = link(&links, 1, gap);
        // Its centre (0.375, 0.375) under the unit emitter: B-3 four times.
        let exact = under_emitter_ff(0.375, 0.375);
        assert!(
            close(l.analytic_ff, exact, 1e-6),
            "{} vs {exact}",
            l.analytic_ff
        );
        assert_eq!(l.form_factor, l.analytic_ff);
        assert_eq!(l.pixel_ff, 0.0);
        assert!(l.fill_in && !l.partial);
        assert_eq!((stats.fill_ins, stats.partial), (1, 0));
        // Nothing else is partial: the gap counts as seen.
        assert!(links.iter().all(|l| !l.partial));
    }
    // Off (the paper's decode), or pixel counting: no link, and the neighbours are partial
    // under the hybrid rule.
    let (links, _) = decode(false, Variant::Hybrid);
    assert_eq!(links.len(), 15);
    assert!(link(&links, 1, node(2, 2, 1)).partial);
    let (links, _) = decode(true, Variant::Hemicube);
    assert_eq!(links.len(), 15);
}

/// The emitter's root shot of the receiver seen whole, but for `node`'s area, which shows
/// polygon 2's root; decoded with hybrid-clamp.
fn decode_with_polygon_2_over(s: &Setup, node: NodeId) -> (Vec<Link>, DecodeStats) {
    let grid = projected_receiver(s, node, pixel(2, NodeId::ROOT, 0.1));
    decode_refined(s, &s.shot(0, NodeId::ROOT), &grid, 0)
}

#[test]
fn a_node_hidden_behind_another_polygon_is_no_gap() {
    // Polygon 2 is a black square at z = 0.5 over [0.2, 0.55]^2, between the emitter and the
    // hidden node (2, 1, 1), whose centre (0.375, 0.375, 0) it hides from (0.5, 0.5, 1): the
    // segment crosses z = 0.5 at (0.4375, 0.4375).
    let s = Setup::parallel_under_black_square(0.2, 0.55);
    let hidden = node(2, 1, 1);
    let (links, stats) = decode_with_polygon_2_over(&s, hidden);
    assert!(links.iter().all(|l| l.node != hidden || l.polygon != 1));
    assert_eq!(stats.fill_ins, 0);
    // Its four neighbours are partially occluded.
    for n in [node(2, 0, 1), node(2, 2, 1), node(2, 1, 0), node(2, 1, 2)] {
        assert!(link(&links, 1, n).partial, "{n:?}");
    }
}

#[test]
fn a_node_whose_pixel_shows_a_polygon_that_does_not_hide_it_is_a_gap() {
    // The same picture with polygon 2 where `parallel` has it, beside the receiver in its
    // plane: the pixel's centre ray saw past the node's edge, and nothing lies between the
    // shooter and the node's centre (a wall's row along the ceiling it meets, seen from the
    // opposite wall at LOD bias 0, was lost this way: 17 % low in a closed box).
    let s = Setup::parallel();
    let gap = node(2, 1, 1);
    let (links, stats) = decode_with_polygon_2_over(&s, gap);
    let l = link(&links, 1, gap);
    assert!(l.fill_in && !l.partial);
    assert!(close(l.analytic_ff, under_emitter_ff(0.375, 0.375), 1e-6));
    assert_eq!(stats.fill_ins, 1);
    assert!(links.iter().all(|l| !l.partial));
}

#[test]
fn blocks_is_the_segment_crossing_the_polygon_short_of_its_end() {
    let square = quad(
        [[0., 0., 0.5], [1., 0., 0.5], [1., 1., 0.5], [0., 1., 0.5]],
        0.5,
        0.0,
        0,
    );
    let eye = DVec3::new(0.5, 0.5, 1.0);
    assert!(blocks(&square, eye, DVec3::new(0.5, 0.5, 0.0)));
    // Through its plane outside its outline; ending on its plane; not reaching it.
    assert!(!blocks(&square, eye, DVec3::new(3.0, 0.5, 0.0)));
    assert!(!blocks(&square, eye, DVec3::new(0.5, 0.5, 0.5)));
    assert!(!blocks(&square, eye, DVec3::new(0.5, 0.5, 0.7)));
    // Parallel to its plane.
    assert!(!blocks(
        &square,
        DVec3::new(0.0, 0.0, 0.5),
        DVec3::new(1.0, 1.0, 0.5)
    ));
    // A triangle (last corner repeated).
    let tri = Polygon::new(
        &[
            DVec3::new(0., 0., 0.5),
            DVec3::new(1., 0., 0.5),
            DVec3::new(0., 1., 0.5),
        ],
        [0.5; 3],
        [0.0; 3],
        0,
    );
    assert!(blocks(&tri, eye, DVec3::new(0.1, 0.1, 0.0)));
    assert!(!blocks(&tri, eye, DVec3::new(1.5, 1.5, 0.0)));
}

/// A polygon's root seen by one pixel: when its analytic value says it covers far less than
/// that pixel (a chair leg seen from across a room, hit by a pixel centre in only some shots),
/// the hybrid variants take the pixel-counted value, which is right on average where the
/// analytic one, delivered only in the shots that hit it, is low by that chance. A root that
/// should cover many pixels, a node below the root, and the analytic variant keep the analytic
/// value.
#[test]
fn a_sub_pixel_root_takes_its_pixel_count_in_the_hybrid_variants() {
    let s = Setup::parallel();
    let one = |n: NodeId, analytic: f32| {
        let mut grid = Grid::new(R);
        grid.fill(H..H + 1, H..H + 1, pixel(1, n, analytic));
        grid
    };
    // A pixel beside the top face's centre: delta form factor about (2/R)^2 / pi (within 2e-3:
    // its centre is sqrt(2)/R off the axis); the emitter's root and the receiver's are both of
    // area 1, so F_pix is that delta.
    let delta = top_ff(H..H + 1, H..H + 1);
    let nominal = 4.0 / (std::f64::consts::PI * f64::from(R * R));
    assert!(close(delta, nominal, 2e-3), "{delta} against {nominal}");
    for variant in [Variant::Hybrid, Variant::HybridClamp] {
        // Expected to cover 1e-5 / 3.1e-4 = 0.03 pixels: sub-pixel.
        let (links, _) = s.decode(&one(NodeId::ROOT, 1e-5), variant);
        let l = link(&links, 1, NodeId::ROOT);
        assert!(close(l.pixel_ff, delta, PIXEL_TOL), "{}", l.pixel_ff);
        assert_eq!(l.form_factor, l.pixel_ff, "{variant:?}");
        // Expected to cover 0.01 / 3.1e-4 = 32 pixels: the analytic value.
        let (links, _) = s.decode(&one(NodeId::ROOT, 0.01), variant);
        let l = link(&links, 1, NodeId::ROOT);
        assert_eq!(l.form_factor, f64::from(0.01f32), "{variant:?}");
        // Below the root the mip choice keeps nodes about a pixel or more: analytic (with
        // the occlusion pass off, which would call it partial for its unseen neighbours).
        let shot = s.shot(0, NodeId::ROOT);
        let (links, _) = s.decode_with(&one(node(1, 0, 0), 1e-5), &shot, variant, false);
        assert_eq!(
            link(&links, 1, node(1, 0, 0)).form_factor,
            f64::from(1e-5f32)
        );
    }
    let (links, _) = s.decode(&one(NodeId::ROOT, 1e-5), Variant::Analytic);
    assert_eq!(
        link(&links, 1, NodeId::ROOT).form_factor,
        f64::from(1e-5f32)
    );
}

/// The shot of the emitter's corner node (1, 0, 0), over `[0, 0.5]^2` at z = 1, and a
/// read-back in which every pixel that sees the receiver shows its root (the mip selection's
/// coarsest link) with the analytic value at its centre, but for the pixels whose ray meets
/// polygon 2 first (when `occluder`), which show polygon 2.
fn corner_shot_of_the_root(s: &Setup, occluder: bool) -> (Shot, Grid) {
    let shot = s.shot(0, node(1, 0, 0));
    let root_ff = point_to_polygon(DVec3::new(0.5, 0.5, 0.0), DVec3::Z, &shot.corners) as f32;
    let grid = paint_receiver(&shot, |p| {
        if occluder && blocks(&s.scene.polygons[2], shot.centre, p) {
            pixel(2, NodeId::ROOT, 0.0)
        } else {
            pixel(1, NodeId::ROOT, root_ff)
        }
    });
    (shot, grid)
}

/// Decodes `grid` as `shot`'s read-back with hybrid-clamp, gaps on, links refined `levels`
/// levels (0: off).
fn decode_refined(s: &Setup, shot: &Shot, grid: &Grid, levels: u8) -> (Vec<Link>, DecodeStats) {
    s.decode_as(grid, shot, Variant::HybridClamp, true, true, levels)
}

#[test]
fn a_coarse_link_over_a_varying_factor_is_received_at_finer_nodes_with_their_own_values() {
    let s = Setup::parallel();
    let (shot, grid) = corner_shot_of_the_root(&s, false);
    // `F(x -> [0, 0.5]^2 at z = 1)` for x on the receiver, exact (B-3).
    let exact = |x: DVec3| rectangle_ff(-x.x, 0.5 - x.x, -x.y, 0.5 - x.y);
    // The receiver's integral of it, by a 400 x 400 midpoint rule over the exact values.
    let m = 400;
    let integral: f64 = (0..m * m)
        .map(|k| {
            let (i, j) = (k % m, k / m);
            exact(DVec3::new(
                (i as f64 + 0.5) / m as f64,
                (j as f64 + 0.5) / m as f64,
                0.0,
            ))
        })
        .sum::<f64>()
        / (m * m) as f64;

    // Off: the root alone, valued at its centre.
    let (links, stats) = decode_refined(&s, &shot, &grid, 0);
    assert_eq!(links.len(), 1);
    assert_eq!((stats.refined, stats.links_by_level[0]), (0, 1));
    let coarse = links[0].form_factor;

    let (links, stats) = decode_refined(&s, &shot, &grid, 2);
    assert_eq!(stats.refined, 1);
    assert_eq!(
        stats.links_by_level[0], 1,
        "counted where the mip selection put it"
    );
    // The links tile the receiver: each leaf lies under exactly one of them.
    for leaf in (0..16).map(|p| NodeId::from_position(2, p)) {
        let n = links
            .iter()
            .filter(|l| l.polygon == 1 && leaf.ancestor(l.node.level) == l.node)
            .count();
        assert_eq!(n, 1, "{leaf:?} in {links:#?}");
    }
    assert!(links.len() > 4, "split below the children: {}", links.len());
    let polygon = &s.scene.polygons[1];
    let mut sum = 0.0;
    for l in &links {
        assert!(l.fill_in && !l.partial, "{l:?}");
        assert_eq!(l.form_factor, l.analytic_ff);
        // Each value is its own centre's: exact where the shooter is near (within two of its
        // diagonals, 0.71), else the parent's times the ratio of the differential-area
        // factors, within 3 % here (a ratio of two values each 4-7 % off at that distance).
        let x = l.node.centre(polygon);
        assert!(
            close(l.form_factor, exact(x), 0.03),
            "{l:?} vs {}",
            exact(x)
        );
        sum += l.form_factor * s.hierarchy.area(1, l.node);
    }
    // The refined links integrate the factor over the receiver far better than its centre.
    let (fine_error, coarse_error) = ((sum - integral).abs(), (coarse - integral).abs());
    assert!(
        fine_error < 0.25 * coarse_error,
        "refined {sum} vs centre {coarse}, exact {integral}"
    );
}

#[test]
fn refinement_on_several_threads_gives_the_links_of_one_in_the_same_order() {
    let s = Setup::parallel();
    let (shot, grid) = corner_shot_of_the_root(&s, false);
    let (base, _) = decode_refined(&s, &shot, &grid, 0);
    let l = base[0];
    // Seven copies of a link that refines, between them copies that do not (partially
    // occluded), so that the threads' ranges each replace some and keep some.
    let links: Vec<Link> = (0..13)
        .map(|i| {
            if i % 2 == 0 {
                l
            } else {
                Link { partial: true, ..l }
            }
        })
        .collect();
    let refine = |threads: usize| {
        let mut decoder = Decoder::new(&s.hierarchy).unwrap();
        decoder.set_refine(2);
        decoder.set_refine_threads(threads, 1);
        let mut out = links.clone();
        let replaced =
            decoder.refine_links(&grid.readback(), &shot, &s.hierarchy, &s.scene, &mut out);
        (replaced, out)
    };
    let (replaced, one) = refine(1);
    assert_eq!(replaced, 7);
    assert!(one.len() > links.len(), "{}", one.len());
    for threads in [2, 3, 4, 13, 20] {
        assert_eq!(
            refine(threads),
            (replaced, one.clone()),
            "{threads} threads"
        );
    }
    // The default threshold leaves a shot this small on one thread.
    let mut decoder = Decoder::new(&s.hierarchy).unwrap();
    decoder.set_refine(2);
    let mut out = links.clone();
    decoder.refine_links(&grid.readback(), &shot, &s.hierarchy, &s.scene, &mut out);
    assert_eq!(out, one);
}

#[test]
fn a_link_is_not_refined_where_a_finer_node_is_hidden_or_it_is_partially_occluded() {
    // A black square at z = 0.5 over [0.53, 0.6]^2: from the shooter's centre (0.25, 0.25, 1)
    // it hides the receiver's [0.81, 0.95]^2, which holds the centre (0.875, 0.875) of leaf
    // (2, 3, 3) but no other leaf's, nor that of its parent (1, 1, 1) at (0.75, 0.75).
    let s = Setup::parallel_under_black_square(0.53, 0.6);
    let (shot, grid) = corner_shot_of_the_root(&s, true);
    let (links, stats) = decode_refined(&s, &shot, &grid, 2);
    assert_eq!(stats.refined, 1);
    let polygon = &s.scene.polygons[1];
    let blocker = &s.scene.polygons[2];
    let hidden: Vec<NodeId> = (0..16)
        .map(|p| NodeId::from_position(2, p))
        .filter(|l| blocks(blocker, shot.centre, l.centre(polygon)))
        .collect();
    assert_eq!(hidden, [node(2, 3, 3)]);
    // Its parent varies (its children's values run from about 0.05 to 0.02) but is received
    // whole, as the mip selection's link would have been below it; no link's centre is hidden.
    let kept = link(&links, 1, node(1, 1, 1));
    assert!(kept.fill_in && !kept.partial);
    assert!(links
        .iter()
        .all(|l| !blocks(blocker, shot.centre, l.node.centre(polygon))));

    // A partially occluded link is never refined. The emitter's root shot, the receiver linked
    // at level 1, with a black square at z = 0.5 over [0.5, 0.75]^2 hiding its quarter
    // [0.5, 1]^2 from (0.5, 0.5, 1): that quarter's neighbours (1, 1, 0) and (1, 0, 1) are
    // partial.
    let s = Setup::parallel_under_black_square(0.5, 0.75);
    let shot = s.shot(0, NodeId::ROOT);
    let grid = paint_receiver(&shot, |p| {
        if blocks(&s.scene.polygons[2], shot.centre, p) {
            pixel(2, NodeId::ROOT, 0.0)
        } else {
            let quarter = node(1, (p.x * 2.0) as u32, (p.y * 2.0) as u32);
            let c = quarter.centre(&s.scene.polygons[1]);
            pixel(1, quarter, under_emitter_ff(c.x, c.y) as f32)
        }
    });
    let (links, stats) = decode_refined(&s, &shot, &grid, 2);
    assert_eq!(stats.partial, 2);
    for q in [node(1, 1, 0), node(1, 0, 1)] {
        assert!(link(&links, 1, q).partial, "{q:?}");
    }
    assert!(links.iter().all(|l| l.node != node(1, 1, 1)));
    // Only the unoccluded quarter may have been split.
    assert!(stats.refined <= 1);
    assert!(links
        .iter()
        .filter(|l| l.node.level == 2)
        .all(|l| l.node.ancestor(1) == node(1, 0, 0)));
}
