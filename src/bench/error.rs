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

/// One reference patch under the lit measure ([`patch_errors`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatchError {
    pub area: f64,
    /// The reference lights it to at least [`LIT_FRACTION`] of the scene's mean: it counts.
    pub lit: bool,
    /// `|B_sol - B_ref| / max(B_ref, floor)` per channel, averaged over channels; non-finite
    /// as infinite. What [`lit_error`] averages.
    pub rel_error: f64,
    /// The same without the absolute value: positive where the solution is brighter.
    pub signed: f64,
}

/// Every reference patch of every polygon (`[polygon][position]`, as
/// [`Reference::radiosity`]) under the lit measure: its area, whether it is lit, and its
/// relative error against the pushed-and-pulled `hierarchy`, with the denominator floor that
/// [`reference::compare`] reported.
pub fn patch_errors(
    scene: &Scene,
    reference: &Reference,
    hierarchy: &Hierarchy,
    floor: f64,
) -> Vec<Vec<PatchError>> {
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
    scene
        .polygons
        .iter()
        .enumerate()
        .map(|(p, poly)| {
            (0..count)
                .map(|pos| {
                    let node = NodeId::from_position(level, pos);
                    let r = reference.radiosity[p][pos as usize];
                    let s = solution_at(hierarchy, p, node);
                    let rel = |k: usize| (s[k] - r[k]) / r[k].max(floor);
                    let finite = |e: f64| if e.is_finite() { e } else { f64::INFINITY };
                    let signed = (0..3).map(rel).sum::<f64>() / 3.0;
                    PatchError {
                        area: node.area(poly),
                        lit: mean3(r) >= threshold,
                        rel_error: finite((0..3).map(|k| rel(k).abs()).sum::<f64>() / 3.0),
                        signed: if signed.is_nan() { 0.0 } else { signed },
                    }
                })
                .collect()
        })
        .collect()
}

/// Error over the lit reference patches (radiosity at least [`LIT_FRACTION`] of the scene's
/// area-weighted mean, channels averaged), with the relative error of [`reference::compare`]:
/// `|B_sol - B_ref| / max(B_ref, floor)` per channel, averaged over channels, non-finite as
/// infinite. `floor` is the one `compare` reported. The area-weighted RMS and the max of
/// [`patch_errors`] over its lit patches.
pub fn lit_error(
    scene: &Scene,
    reference: &Reference,
    hierarchy: &Hierarchy,
    floor: f64,
) -> LitError {
    let (mut sq, mut area, mut lit_area, mut max) = (0.0, 0.0, 0.0, 0.0f64);
    for e in patch_errors(scene, reference, hierarchy, floor)
        .iter()
        .flatten()
    {
        area += e.area;
        if !e.lit {
            continue;
        }
        sq += e.area * e.rel_error * e.rel_error;
        lit_area += e.area;
        max = max.max(e.rel_error);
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
