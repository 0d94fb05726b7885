//! The error measures: the solution against the reference, over all patches and over the lit
//! ones (see [`crate::bench`]).

use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::node::NodeId;
use crate::reference::{self, ErrorStats, Reference};
use crate::scene::{Rgb, Scene};
use serde::Serialize;

/// A reference patch is *lit* when its channel-averaged radiosity is at least this fraction of
/// the scene's area-weighted mean (the reference's own lit error estimate uses the same).
pub use crate::reference::LIT_FRACTION;

/// The error over the lit reference patches (see [`crate::bench`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LitError {
    pub rms_rel_error: f64,
    pub max_rel_error: f64,
    /// Area of the dark (excluded) patches over the scene's area.
    pub dark_area_fraction: f64,
}

/// The solution's radiosity at a reference node (see [`crate::bench`]). Every polygon must be
/// clean (call `push_pull_all` first).
fn solution_at(hierarchy: &Hierarchy, p: usize, node: NodeId) -> Rgb {
    hierarchy.radiosity(p, hierarchy.clamp_to_depth(p, node))
}

/// Error over all patches of a pushed-and-pulled hierarchy against `reference`, at the
/// reference's level ([`reference::compare`]).
pub fn solution_error(scene: &Scene, reference: &Reference, hierarchy: &Hierarchy) -> ErrorStats {
    debug_assert!(
        (0..hierarchy.polygon_count()).all(|p| !hierarchy.is_dirty(p)),
        "solution_error needs every polygon push-pulled"
    );
    reference::compare(scene, reference, |p, node| solution_at(hierarchy, p, node))
}

/// Error over the lit reference patches (radiosity at least [`LIT_FRACTION`] of the scene's
/// area-weighted mean, channels averaged), with the relative error of [`reference::compare`]:
/// `|B_sol - B_ref| / max(B_ref, floor)` per channel, averaged over channels, non-finite as
/// infinite. `floor` is the one `compare` reported.
pub fn lit_error(
    scene: &Scene,
    reference: &Reference,
    hierarchy: &Hierarchy,
    floor: f64,
) -> LitError {
    let level = reference.level;
    let count = 1u32 << (2 * level);
    let mean3 = |b: Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let (mut area, mut mean) = (0.0, 0.0);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let a = NodeId::from_position(level, pos).area(poly);
            area += a;
            mean += a * mean3(reference.radiosity[p][pos as usize]);
        }
    }
    let threshold = if area > 0.0 {
        LIT_FRACTION * mean / area
    } else {
        0.0
    };
    let (mut sq, mut lit_area, mut max) = (0.0, 0.0, 0.0f64);
    for (p, poly) in scene.polygons.iter().enumerate() {
        for pos in 0..count {
            let node = NodeId::from_position(level, pos);
            let r = reference.radiosity[p][pos as usize];
            if mean3(r) < threshold {
                continue;
            }
            let a = node.area(poly);
            let s = solution_at(hierarchy, p, node);
            let e = (0..3)
                .map(|k| (s[k] - r[k]).abs() / r[k].max(floor))
                .sum::<f64>()
                / 3.0;
            let e = if e.is_finite() { e } else { f64::INFINITY };
            sq += a * e * e;
            lit_area += a;
            max = max.max(e);
        }
    }
    LitError {
        rms_rel_error: if lit_area > 0.0 {
            (sq / lit_area).sqrt()
        } else {
            0.0
        },
        max_rel_error: max,
        dark_area_fraction: if area > 0.0 {
            1.0 - lit_area / area
        } else {
            0.0
        },
    }
}
