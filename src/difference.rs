//! The CPU reference and a solution's error against it as pictures, through the same renderer
//! as every solution ([`crate::render`]): the renderer draws a [`Hierarchy`], so both become
//! hierarchies with every polygon at the reference's level.
//!
//! - [`reference_hierarchy`]: each leaf holds its reference patch's radiosity, each inner node
//!   the area-weighted mean of its leaves ([`Reference::radiosity_at`]); nothing unshot, so no
//!   ambient term applies.
//! - [`difference`]: each leaf holds a false colour of the patch's relative difference under
//!   the bench's lit measure ([`patch_errors`], the numbers [`lit_error`] averages): its size
//!   is the channel-averaged `|B_sol - B_ref| / max(B_ref, floor)`, its sign that of the
//!   channel-averaged signed difference. Red where the solution is brighter, blue where it is
//!   darker, white where they agree, full colour at `full_scale` (default
//!   [`DEFAULT_FULL_SCALE`], 20 %) and beyond; the patches the measure leaves out as dark are
//!   grey. Drawn flat ([`RenderSettings::show_patches`]) at exposure 0, so a PNG pixel holds
//!   the colour exactly; [`with_colour_bar`] adds the scale below the image.
//!
//! The colours are mixed in sRGB: at relative difference `d`, `t = min(|d| / full_scale, 1)`,
//! red `(1, 1 - t, 1 - t)` and blue `(1 - t, 1 - t, 1)`. A hierarchy leaf holds `pi` times the
//! colour's linear value, since the renderer shows `B / pi`.

use crate::bench::{lit_error, patch_errors, solution_error, LitError};
use crate::error::{Error, Result, Setting};
use crate::radiosity::hierarchy::{Hierarchy, HierarchySettings};
use crate::radiosity::node::NodeId;
use crate::reference::{ErrorStats, Reference};
use crate::render::Image;
#[cfg(doc)]
use crate::render::RenderSettings;
use crate::scene::{Rgb, Scene};
use serde::Serialize;
use std::f64::consts::PI;

/// Relative difference shown in full colour unless told otherwise: 20 %.
pub const DEFAULT_FULL_SCALE: f64 = 0.2;

/// The sRGB colour of the patches the lit measure leaves out (mid grey).
pub const DARK_COLOUR: Rgb = [0.5; 3];

/// A hierarchy of `scene` with every polygon at `level` and leaf `(p, node)` holding
/// `leaf(p, node)`, inner nodes the area-weighted means of their children; nothing unshot or
/// pending.
fn patch_hierarchy(
    scene: &Scene,
    level: u8,
    leaf: impl Fn(usize, NodeId) -> Rgb,
) -> Result<Hierarchy> {
    let settings = HierarchySettings {
        // Every polygon at `level`: the finest leaves the depth rule allows, capped there.
        patch_size: f64::MIN_POSITIVE,
        max_level: level,
        leave_out: false,
        ..HierarchySettings::for_scene(scene)
    };
    let mut h = Hierarchy::new(scene, &settings)?;
    let mut state = h.export_state();
    for p in 0..scene.polygons.len() {
        let d = h.depth(p);
        // Leaves first, then each level above from the one below.
        for l in (0..=d).rev() {
            for pos in 0..1u32 << (2 * l) {
                let node = NodeId::from_position(l, pos);
                let b = if l == d {
                    leaf(p, node)
                } else {
                    let (mut sum, mut area) = ([0.0; 3], 0.0);
                    for c in node.children() {
                        let a = h.area(p, c);
                        let v = state.b[h.global_index(p, c)];
                        for k in 0..3 {
                            sum[k] += a * v[k];
                        }
                        area += a;
                    }
                    if area > 0.0 {
                        sum.map(|v| v / area)
                    } else {
                        state.b[h.global_index(p, node.children()[0])]
                    }
                };
                state.b[h.global_index(p, node)] = b;
            }
        }
    }
    state.db.fill([0.0; 3]);
    state.di.fill([0.0; 3]);
    state.unshot_power.fill([0.0; 3]);
    state.dirty.fill(false);
    state.unpushed_levels.fill(0);
    h.restore_state(state)?;
    Ok(h)
}

/// The reference as a hierarchy for the renderer (see the module doc). A polygon too small for
/// the depth rule to reach the reference's level (zero area) holds the mean of its patches.
pub fn reference_hierarchy(scene: &Scene, reference: &Reference) -> Result<Hierarchy> {
    if reference.radiosity.len() != scene.polygons.len() {
        return Err(Error::Mismatch(format!(
            "the reference has {} polygons, the scene {}",
            reference.radiosity.len(),
            scene.polygons.len()
        )));
    }
    patch_hierarchy(scene, reference.level, |p, node| {
        reference.radiosity_at(scene, p, node)
    })
}

/// The sRGB colour of relative difference `d` (see the module doc).
pub fn colour(d: f64, full_scale: f64) -> Rgb {
    let t = (d.abs() / full_scale).min(1.0);
    let t = if t.is_nan() { 0.0 } else { t };
    if d > 0.0 {
        [1.0, 1.0 - t, 1.0 - t]
    } else {
        [1.0 - t, 1.0 - t, 1.0]
    }
}

/// The linear value of an sRGB-coded one (IEC 61966-2-1), the inverse of
/// [`crate::render::srgb_encode`].
pub fn srgb_decode(v: f64) -> f64 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// What [`difference`] measured: the bench's two measures of the solution against the
/// reference, and how much of the lit area is brighter or darker than it.
#[derive(Clone, Debug, Serialize)]
pub struct Difference {
    /// Over the lit patches: the image's colours are its per-patch values.
    pub lit: LitError,
    /// Over every patch ([`crate::reference::compare`]).
    pub all: ErrorStats,
    /// Relative difference shown in full colour.
    pub full_scale: f64,
    /// Area fractions of the lit area where the solution is brighter, darker.
    pub brighter_fraction: f64,
    pub darker_fraction: f64,
    /// The reference's level and own error estimate.
    pub reference_level: u8,
    pub reference_error_estimate: f64,
    /// Per object (in the scene's order, objects of no area left out): its area-weighted mean
    /// radiosity in the solution and in the reference.
    pub objects: Vec<ObjectMeans>,
}

/// One object's mean radiosity in a solution and in the reference.
#[derive(Clone, Debug, Serialize)]
pub struct ObjectMeans {
    pub name: String,
    pub area: f64,
    pub solution: Rgb,
    pub reference: Rgb,
}

impl ObjectMeans {
    /// `solution / reference - 1` of the channel sums (0 when the reference is black).
    pub fn relative(&self) -> f64 {
        let (s, r): (f64, f64) = (self.solution.iter().sum(), self.reference.iter().sum());
        if r > 0.0 {
            s / r - 1.0
        } else {
            0.0
        }
    }
}

/// Every object's mean radiosity in `solution` (pushed and pulled) and in `reference`.
pub fn object_means(
    scene: &Scene,
    reference: &Reference,
    solution: &Hierarchy,
) -> Result<Vec<ObjectMeans>> {
    let theirs = reference_hierarchy(scene, reference)?.object_means(scene);
    Ok(solution
        .object_means(scene)
        .into_iter()
        .zip(theirs)
        .filter(|((_, area, _), _)| *area > 0.0)
        .map(|((name, area, solution), (_, _, reference))| ObjectMeans {
            name,
            area,
            solution,
            reference,
        })
        .collect())
}

/// Checks a full-colour scale: finite and positive.
pub fn check_full_scale(full_scale: f64) -> Result<()> {
    if full_scale.is_finite() && full_scale > 0.0 {
        Ok(())
    } else {
        Err(Error::setting(
            Setting::DifferenceScale,
            format!("{full_scale} must be finite and > 0"),
        ))
    }
}

/// The header of [`patch_table`].
pub const PATCH_TABLE_HEADER: &str = "polygon,object,level,x,y,centre_x,centre_y,centre_z,area,\
lit,solution,reference,rel_error,signed_error";

/// Every reference patch of `solution` (pushed and pulled) against `reference` as CSV, one row
/// per patch: its polygon, object name, node (level, x, y) and centre, area, whether the lit
/// measure counts it, both radiosities (channel means) and the relative error the lit measure
/// averages (with its sign: positive where the solution is brighter). Where the error lives by
/// any class of patch a reader cares to form: the rows' `area * rel_error^2` over the lit ones
/// sum to the lit RMS squared times the lit area.
pub fn patch_table(scene: &Scene, reference: &Reference, solution: &Hierarchy) -> String {
    use std::fmt::Write;
    let all = solution_error(scene, reference, solution);
    let patches = patch_errors(scene, reference, solution, all.floor);
    let mean3 = |b: Rgb| (b[0] + b[1] + b[2]) / 3.0;
    let mut out = String::from(PATCH_TABLE_HEADER);
    out.push('\n');
    let level = reference.level;
    for (p, row) in patches.iter().enumerate() {
        let poly = &scene.polygons[p];
        for (pos, e) in row.iter().enumerate() {
            let n = NodeId::from_position(level, pos as u32);
            let c = n.centre(poly);
            let ours = solution.radiosity(p, solution.clamp_to_depth(p, n));
            let name = scene.objects.get(poly.object).map_or("", String::as_str);
            let _ = writeln!(
                out,
                "{p},{},{level},{},{},{},{},{},{},{},{},{},{},{}",
                crate::bench::csv_field(name),
                n.x,
                n.y,
                c.x,
                c.y,
                c.z,
                e.area,
                u8::from(e.lit),
                mean3(ours),
                mean3(reference.radiosity[p][pos]),
                e.rel_error,
                e.signed
            );
        }
    }
    out
}

/// The false-colour hierarchy of `solution` (pushed and pulled) against `reference`, and the
/// numbers it shows (see the module doc). `full_scale` must be finite and positive.
pub fn difference(
    scene: &Scene,
    reference: &Reference,
    solution: &Hierarchy,
    full_scale: f64,
) -> Result<(Hierarchy, Difference)> {
    check_full_scale(full_scale)?;
    if reference.radiosity.len() != scene.polygons.len()
        || solution.polygon_count() != scene.polygons.len()
    {
        return Err(Error::Mismatch(format!(
            "the reference has {} polygons, the solution {}, the scene {}",
            reference.radiosity.len(),
            solution.polygon_count(),
            scene.polygons.len()
        )));
    }
    let all = solution_error(scene, reference, solution);
    let lit = lit_error(scene, reference, solution, all.floor);
    let patches = patch_errors(scene, reference, solution, all.floor);
    let (mut lit_area, mut brighter, mut darker) = (0.0, 0.0, 0.0);
    for e in patches.iter().flatten().filter(|e| e.lit) {
        lit_area += e.area;
        if e.signed > 0.0 {
            brighter += e.area;
        } else if e.signed < 0.0 {
            darker += e.area;
        }
    }
    let frac = |a: f64| if lit_area > 0.0 { a / lit_area } else { 0.0 };
    let objects = object_means(scene, reference, solution)?;
    let h = patch_hierarchy(scene, reference.level, |p, node| {
        // The leaf is the patch, or (a polygon the depth rule keeps coarser) its first patch.
        let s = reference.level - node.level;
        let patch = NodeId::new(reference.level, node.x << s, node.y << s);
        let e = &patches[p][patch.position() as usize];
        let c = if e.lit {
            colour(e.signed.signum() * e.rel_error, full_scale)
        } else {
            DARK_COLOUR
        };
        c.map(|v| PI * srgb_decode(v))
    })?;
    Ok((
        h,
        Difference {
            lit,
            all,
            full_scale,
            brighter_fraction: frac(brighter),
            darker_fraction: frac(darker),
            reference_level: reference.level,
            reference_error_estimate: reference.error_estimate,
            objects,
        },
    ))
}

/// A `width x height` false-colour image of per-block relative differences
/// ([`crate::reference::path::compare_blocks`]: `block x block` pixels each, row by row):
/// each block in [`colour`] at `full_scale`, a block left out (`None`) and the pixels past the
/// last whole block in [`DARK_COLOUR`], as linear radiance (a PNG at exposure 0 holds the
/// colours exactly).
pub fn block_map(
    width: u32,
    height: u32,
    block: u32,
    errors: &[Option<f64>],
    full_scale: f64,
) -> Image {
    let linear = |c: Rgb| c.map(|v| srgb_decode(v) as f32);
    let columns = width.checked_div(block).unwrap_or(0);
    let rows = height.checked_div(block).unwrap_or(0);
    let mut radiance = Vec::with_capacity(width as usize * height as usize);
    for y in 0..height {
        for x in 0..width {
            let (bx, by) = (x / block.max(1), y / block.max(1));
            let e = (bx < columns && by < rows)
                .then(|| errors.get((by * columns + bx) as usize).copied().flatten())
                .flatten();
            radiance.push(linear(match e {
                Some(d) => colour(d, full_scale),
                None => DARK_COLOUR,
            }));
        }
    }
    Image {
        width,
        height,
        radiance,
    }
}

/// `img` with a colour bar below it: `max(4, height / 16)` rows running from full blue
/// (`-full_scale`, left) through white (0, the middle) to full red (`+full_scale`, right), in
/// the linear radiance the renderer writes (so a PNG at exposure 0 holds the colours exactly).
pub fn with_colour_bar(img: &Image, full_scale: f64) -> Image {
    let rows = (img.height / 16).max(4);
    let mut radiance = img.radiance.clone();
    let w = img.width.max(1);
    for _ in 0..rows {
        for x in 0..img.width {
            let d = full_scale * (2.0 * (f64::from(x) + 0.5) / f64::from(w) - 1.0);
            let c = colour(d, full_scale);
            radiance.push(c.map(|v| srgb_decode(v) as f32));
        }
    }
    Image {
        width: img.width,
        height: img.height + rows,
        radiance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::srgb_encode;

    /// Two by one blocks of 2 x 2 pixels and a column past the last whole block: each block in
    /// its colour, the left-out one and the extra column grey.
    #[test]
    fn the_block_map_colours_each_block_and_greys_the_rest() {
        let img = block_map(5, 2, 2, &[Some(0.1), None], 0.2);
        assert_eq!((img.width, img.height, img.radiance.len()), (5, 2, 10));
        let want = |c: Rgb| c.map(|v| srgb_decode(v) as f32);
        for y in 0..2 {
            for x in 0..5 {
                let expected = match x {
                    0 | 1 => want(colour(0.1, 0.2)),
                    _ => want(DARK_COLOUR),
                };
                assert_eq!(img.radiance[y * 5 + x], expected, "{x}, {y}");
            }
        }
    }

    #[test]
    fn colours_run_from_blue_through_white_to_red() {
        assert_eq!(colour(0.0, 0.2), [1.0; 3]);
        assert_eq!(colour(0.2, 0.2), [1.0, 0.0, 0.0]);
        assert_eq!(colour(5.0, 0.2), [1.0, 0.0, 0.0]);
        assert_eq!(colour(-0.2, 0.2), [0.0, 0.0, 1.0]);
        assert_eq!(colour(f64::INFINITY, 0.2), [1.0, 0.0, 0.0]);
        let half = colour(-0.1, 0.2);
        assert!((half[0] - 0.5).abs() < 1e-12 && half[2] == 1.0);
        // The standard's two pieces meet to within 1e-7 at 0.04045; elsewhere exact inverses.
        for v in [0.0, 0.01, 0.2, 0.5, 1.0] {
            assert!((srgb_encode(srgb_decode(v)) - v).abs() < 1e-12, "{v}");
        }
        assert!((srgb_encode(srgb_decode(0.040_45)) - 0.040_45).abs() < 1e-6);
    }
}
