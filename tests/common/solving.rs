//! Solving and shooting for the stability tests: settings, a solver on a device, object means,
//! report checks, one rendered shot's links and error statistics against the twin.

use miprad::radiosity::decode::{Decoder, Link, Variant};
use miprad::radiosity::hemicube::{Hemicube, Shot};
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::node::NodeId;
use miprad::radiosity::report::Report;
use miprad::radiosity::solver::SolveSettings;
use miprad::scene::Scene;
use miprad::session::Session;
use miprad::vk::Gpu;

pub fn settings(scene: &Scene, variant: Variant) -> SolveSettings {
    let mut s = SolveSettings::for_scene(scene);
    s.variant = variant;
    s
}

/// Object means (channel 0) by name after a full solve through `session::solve`.
pub fn solve_means(gpu: &Gpu, scene: &Scene, s: &SolveSettings) -> Vec<(String, [f64; 3])> {
    let solved = miprad::session::solve(gpu, scene, s, |_| {}).expect("solve");
    assert_finite_report(&solved.report);
    solved
        .report
        .objects
        .iter()
        .map(|o| (o.name.clone(), o.mean_radiosity))
        .collect()
}

pub fn mean_of(means: &[(String, [f64; 3])], name: &str) -> [f64; 3] {
    means
        .iter()
        .find(|m| m.0 == name)
        .unwrap_or_else(|| panic!("no object {name}"))
        .1
}

/// No NaN or Inf in a report's powers, object means and shot records.
pub fn assert_finite_report(r: &Report) {
    let p = &r.power;
    for v in p.emitted.iter().chain(&p.total).chain(&p.unshot) {
        assert!(v.is_finite(), "report power {p:?}");
    }
    assert!(r.unshot_fraction.is_finite());
    for o in &r.objects {
        assert!(
            o.mean_radiosity.iter().all(|v| v.is_finite()) && o.area.is_finite(),
            "object {}: {:?}",
            o.name,
            o.mean_radiosity
        );
    }
    for h in &r.history {
        assert!(
            h.unshot_fraction.is_finite() && h.power.iter().all(|v| v.is_finite()),
            "shot {}: {h:?}",
            h.index
        );
    }
}

/// The shot a hemicube would render for a whole polygon at resolution `res`.
pub fn root_shot(scene: &Scene, polygon: usize, res: u32) -> Shot {
    let poly = &scene.polygons[polygon];
    Shot::of_node(polygon, poly, NodeId::ROOT, poly.area, res)
}

/// Renders one shot of `shooter` (its whole polygon) with the analytic variant and returns its
/// links, after checking that every pixel's ID named a node.
pub fn render_links(
    gpu: &Gpu,
    scene: &Scene,
    s: &SolveSettings,
    shot: &Shot,
) -> (Hierarchy, Vec<Link>) {
    let mut session = Session::new(gpu, scene, s).unwrap();
    let (hemicube, hierarchy) = session.solver.hemicube_and_hierarchy();
    let mut decoder = Decoder::new(hierarchy).unwrap();
    decoder.set_acos(s.acos);
    let mut links = Vec::new();
    let readback = hemicube.render(shot).unwrap();
    let stats = decoder.decode(
        &readback,
        shot,
        hierarchy,
        scene,
        Variant::Analytic,
        &mut links,
    );
    assert_eq!(stats.invalid, 0, "pixels with invalid IDs");
    (session.into_solver().hierarchy, links)
}

/// Max absolute and relative error of a set of (measured, exact) pairs; the relative error
/// only over pairs whose exact value is at least `rel_floor` (below it only the absolute
/// error means anything for f32).
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrStats {
    pub n: usize,
    pub max_abs: f64,
    pub max_rel: f64,
    /// The exact value where `max_rel` occurred.
    pub at: f64,
    /// The largest exact value seen.
    pub max_exact: f64,
}

impl ErrStats {
    pub fn add(&mut self, measured: f64, exact: f64, rel_floor: f64) {
        self.n += 1;
        let e = (measured - exact).abs();
        self.max_abs = self.max_abs.max(e);
        self.max_exact = self.max_exact.max(exact.abs());
        if exact.abs() >= rel_floor && e / exact.abs() > self.max_rel {
            self.max_rel = e / exact.abs();
            self.at = exact;
        }
    }
}
