//! Read-back pixels to links: for every node seen in the hemicube, its pixel-counted form
//! factor (sum of delta form factors), its analytic form factor (from the shader), whether it
//! is estimated partially occluded, and the form factor the chosen variant uses.
//!
//! Invariants kept per shot:
//! - each receiving area is counted once: when the hardware's mip choice shows a node and one of
//!   its descendants in the same shot (the level varies across a polygon seen at varying
//!   distance, and neighbouring 2x2 pixel blocks may sample adjacent levels), the descendants
//!   keep their links and the coarse node's pixels go to the rest of its area ("finest wins";
//!   a first "coarsest wins" version let a far, coarse node stand for the near floor under a
//!   light: tests/lights.rs `a_light_close_over_a_huge_floor`);
//! - a node that falls between pixel centres is still linked: when a seen node's same-level
//!   neighbour faces the shooter, nothing of it was seen, and the pixel its centre projects to
//!   shows its own polygon, or another polygon that does not lie between the shooter and the
//!   node's centre (a polygon meeting it at an edge, seen past that edge by the pixel's centre
//!   ray), it was visible but sampled by no pixel centre (its texels are smaller than pixels
//!   where the mip choice rounds down, as at LOD bias 0); it gets a link with the analytic
//!   value of its centre (the f64 twin) and counts as seen ("gaps");
//! - a node is partially occluded when a same-level neighbour in its polygon faces the shooter
//!   but neither it, nor an ancestor, nor a descendant was seen (a gap counts as seen).
//!
//! Scratch arrays are dense over the hierarchy's nodes and reset by an epoch stamp, so a shot
//! costs O(pixels + seen nodes x depth), never O(nodes).

use crate::error::{try_vec, Result};
use crate::radiosity::formfactor::{
    differential_area, point_to_polygon, point_to_polygon_table, AcosMode, AcosTable,
};
use crate::radiosity::hemicube::{
    delta_form_factors, face_matrices, fill_delta_form_factors, pixel_count, pixel_of_direction_in,
    Readback, Shot,
};
use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::node::NodeId;
use crate::radiosity::par;
use crate::scene::{Polygon, Scene};
use glam::DVec3;
use std::collections::HashMap;

/// Which form factor a link uses (docs/method.md, section 1.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Classic pixel counting for every node.
    Hemicube,
    /// The analytic value for every seen node: binary visibility.
    Analytic,
    /// Pixel counting for partially occluded nodes, analytic elsewhere.
    Hybrid,
    /// As `Hybrid`, with the pixel-counted value clamped to at most the analytic one.
    HybridClamp,
}

impl Variant {
    pub const ALL: [Variant; 4] = [
        Variant::Hemicube,
        Variant::Analytic,
        Variant::Hybrid,
        Variant::HybridClamp,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Hemicube => "hemicube",
            Variant::Analytic => "analytic",
            Variant::Hybrid => "hybrid",
            Variant::HybridClamp => "hybrid-clamp",
        }
    }

    /// True when the variant needs the partial-occlusion estimate.
    pub fn needs_occlusion(self) -> bool {
        matches!(self, Variant::Hybrid | Variant::HybridClamp)
    }
}

/// One receiver of a shot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Link {
    pub polygon: usize,
    pub node: NodeId,
    /// `F(node -> shooter)` as the variant chose it.
    pub form_factor: f64,
    /// Pixel-counted `F(node -> shooter)` (delta form factors times `A_shooter / A_node`).
    pub pixel_ff: f64,
    /// Analytic `F(node -> shooter)` at the node's centre.
    pub analytic_ff: f64,
    pub partial: bool,
    /// A fill-in of a split node: its analytic value comes from the f64 twin, not the shader.
    pub fill_in: bool,
}

/// Counts of one decode.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct DecodeStats {
    /// Pixels with a polygon ID (`r` not 0), invalid ones included.
    pub pixels: usize,
    /// Distinct nodes seen, before merging.
    pub nodes_seen: usize,
    /// Seen nodes that also had a seen descendant, split into fill-ins ("finest wins").
    pub merged: usize,
    /// Links whose analytic value comes from the f64 twin: sub-nodes linked to carry a split
    /// node's pixels, and gaps (visible nodes between pixel centres, the module doc).
    pub fill_ins: usize,
    /// Links estimated partially occluded.
    pub partial: usize,
    /// The part of the hemisphere the linked pixels cover: their delta form factors over the
    /// whole hemicube's (1 when every pixel names a node, as inside a closed box).
    pub covered: f64,
    /// Pixels whose IDs do not name a node: out of range, or not whole numbers (a fraction,
    /// a negative, NaN or infinite). Either would be a backend bug.
    pub invalid: usize,
    /// The links made, by the linked node's level (index 0 the polygon's root): where the mip
    /// selection placed the receivers. Not kept in a saved solution (zero for resumed shots).
    pub links_by_level: [usize; LINK_LEVELS],
    /// Links received finer than the mip selection placed them ([`Decoder::set_refine`]),
    /// each replaced by its node's descendants. Not kept in a saved solution.
    pub refined: usize,
}

/// A node whose children's analytic factors differ by more than this fraction of their mean
/// is received at its children ([`Decoder::set_refine`]). At a tenth, the short block's face
/// that the light reaches at grazing incidence, linked two rows of patches to a node, kept
/// its rows alternating by 6.5 % in the light's direct share (the factor grows by about that
/// much per row up the face); at 0.05 by 0.9 %.
pub const REFINE_SPREAD: f64 = 0.05;

/// A polygon's root expected to cover fewer pixels than this takes its pixel-counted factor.
pub const SUB_PIXEL: f64 = 2.0;

/// Levels a link can be at: 0 to [`crate::radiosity::node::MAX_LEVEL`].
pub const LINK_LEVELS: usize = crate::radiosity::node::MAX_LEVEL as usize + 1;

/// An ID channel's value as the integer it encodes, or `None` when it is no whole number in
/// `[0, 2^24]` (the integers an `f32` holds exactly): a cast would truncate a fraction onto
/// some node, and NaN or a value in (0, 1) onto 0, which underflows as `polygon ID + 1`.
fn whole(v: f32) -> Option<u32> {
    ((0.0..=16_777_216.0).contains(&v) && v.fract() == 0.0).then_some(v as u32)
}

/// Reusable decode state.
pub struct Decoder {
    deltas: HashMap<u32, Vec<f32>>,
    /// Per resolution, the sum of the whole hemicube's delta form factors (1 + O(1/R^2)).
    delta_totals: HashMap<u32, f64>,
    epoch: u32,
    seen_stamp: Vec<u32>,
    /// Stamped on every ancestor of a seen node.
    cover_stamp: Vec<u32>,
    pixel_sum: Vec<f64>,
    /// Pixels per seen node, beside their sum.
    pixel_count: Vec<u32>,
    analytic: Vec<f32>,
    seen: Vec<(usize, NodeId, usize)>,
    /// Stamped on the gaps: seen by their neighbours' pixels, not their own.
    gap_stamp: Vec<u32>,
    /// The acos table for fill-ins when the shader uses it (`--acos table`).
    acos_table: Option<AcosTable>,
    /// Whether gaps are linked (on by default; off reproduces the paper's decode).
    gaps: bool,
    /// Per seen node before the gaps (when gaps are linked), the same-level neighbours
    /// (bit `k` for direction `k` of [`NEIGHBOURS`]) that faced the shooter and were not
    /// touched when the gaps were looked for: the only ones the occlusion test must look at
    /// again, since a shot's stamps are only ever added.
    occlusion_candidates: Vec<u8>,
    /// How many levels finer an unoccluded link is received ([`Decoder::set_refine`]).
    refine: u8,
    /// Threads the refinement may run on, and the fewest links it splits among them.
    refine_threads: usize,
    refine_parallel_from: usize,
}

impl Decoder {
    pub fn new(hierarchy: &Hierarchy) -> Result<Decoder> {
        let n = hierarchy.node_count();
        Ok(Decoder {
            deltas: HashMap::new(),
            delta_totals: HashMap::new(),
            epoch: 0,
            seen_stamp: try_vec(n, 0, "decode scratch")?,
            cover_stamp: try_vec(n, 0, "decode scratch")?,
            pixel_sum: try_vec(n, 0.0, "decode scratch")?,
            pixel_count: try_vec(n, 0, "decode scratch")?,
            analytic: try_vec(n, 0.0, "decode scratch")?,
            seen: Vec::new(),
            gap_stamp: try_vec(n, 0, "decode scratch")?,
            acos_table: None,
            gaps: true,
            occlusion_candidates: Vec::new(),
            refine: 0,
            refine_threads: par::default_threads(),
            refine_parallel_from: REFINE_PARALLEL_FROM,
        })
    }

    /// Builds the delta form factors of resolution `res` ahead of `decode`, so that a host
    /// allocation failure is an error instead of an abort (decode builds them itself if not).
    pub fn prepare(&mut self, res: u32) -> Result<()> {
        if let std::collections::hash_map::Entry::Vacant(slot) = self.deltas.entry(res) {
            let mut table = try_vec(pixel_count(res), 0.0f32, "delta form factors")?;
            fill_delta_form_factors(res, &mut table);
            slot.insert(table);
        }
        Ok(())
    }

    /// Fill-ins take their analytic value with the same angles as the shader.
    pub fn set_acos(&mut self, mode: AcosMode) {
        self.acos_table = (mode == AcosMode::Table).then(AcosTable::paper);
    }

    /// Links the gaps, visible nodes between pixel centres (the module doc), or not.
    pub fn set_gaps(&mut self, on: bool) {
        self.gaps = on;
    }

    /// Receive a link that is not partially occluded at finer nodes where its analytic factor
    /// varies across its node, at most `levels` levels below it, each with the value at its
    /// own centre (`Decoder::refine_links`). 0 keeps the links where the mip selection put
    /// them.
    pub fn set_refine(&mut self, levels: u8) {
        self.refine = levels;
    }

    /// Refines on up to `threads` threads where a shot has at least `from` links (by default
    /// [`par::default_threads`], from [`REFINE_PARALLEL_FROM`] links):
    /// the links come out the same, in the same order, however many run.
    pub fn set_refine_threads(&mut self, threads: usize, from: usize) {
        self.refine_threads = threads.max(1);
        self.refine_parallel_from = from;
    }

    /// Decodes one read-back into `links` (cleared first).
    pub fn decode(
        &mut self,
        readback: &Readback<'_>,
        shot: &Shot,
        hierarchy: &Hierarchy,
        scene: &Scene,
        variant: Variant,
        links: &mut Vec<Link>,
    ) -> DecodeStats {
        self.decode_with(readback, shot, hierarchy, scene, variant, true, links)
    }

    /// As [`Decoder::decode`]; `occlusion: false` skips the partial-occlusion pass, for a shot
    /// proven to see no occluder (every link then takes the analytic value).
    #[allow(clippy::too_many_arguments)]
    pub fn decode_with(
        &mut self,
        readback: &Readback<'_>,
        shot: &Shot,
        hierarchy: &Hierarchy,
        scene: &Scene,
        variant: Variant,
        occlusion: bool,
        links: &mut Vec<Link>,
    ) -> DecodeStats {
        links.clear();
        self.seen.clear();
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.seen_stamp.fill(0);
            self.cover_stamp.fill(0);
            self.gap_stamp.fill(0);
            self.epoch = 1;
        }
        let epoch = self.epoch;
        let mut stats = DecodeStats::default();
        let deltas = self
            .deltas
            .entry(readback.res)
            .or_insert_with(|| delta_form_factors(readback.res));
        debug_assert_eq!(deltas.len(), readback.pixels.len());

        // Pass over the pixels; runs of one node along a row reuse the last lookup.
        let mut last_key = [0.0f32; 3];
        let mut last_index = usize::MAX;
        for (px, &delta) in readback.pixels.iter().zip(deltas.iter()) {
            if px[0] == 0.0 {
                continue;
            }
            stats.pixels += 1;
            let key = [px[0], px[1], px[2]];
            if key != last_key || last_index == usize::MAX {
                last_key = key;
                last_index = usize::MAX;
                let (Some(id), Some(position), Some(level)) =
                    (whole(px[0]), whole(px[1]), whole(px[2]))
                else {
                    stats.invalid += 1;
                    continue;
                };
                let poly = id as usize - 1; // id >= 1: px[0] is not 0
                if poly >= hierarchy.polygon_count()
                    || level > u32::from(hierarchy.depth(poly))
                    || u64::from(position) >= 1u64 << (2 * level)
                {
                    stats.invalid += 1;
                    continue;
                }
                let node = NodeId::from_position(level as u8, position);
                let g = hierarchy.global_index(poly, node);
                if self.seen_stamp[g] != epoch {
                    self.seen_stamp[g] = epoch;
                    self.pixel_sum[g] = 0.0;
                    self.pixel_count[g] = 0;
                    self.analytic[g] = px[3];
                    self.seen.push((poly, node, g));
                }
                last_index = g;
            }
            self.pixel_sum[last_index] += f64::from(delta);
            self.pixel_count[last_index] += 1;
        }
        stats.nodes_seen = self.seen.len();
        let total = *self
            .delta_totals
            .entry(readback.res)
            .or_insert_with(|| deltas.iter().map(|&d| f64::from(d)).sum());
        let covered: f64 = self.seen.iter().map(|&(_, _, g)| self.pixel_sum[g]).sum();
        stats.covered = if total > 0.0 { covered / total } else { 0.0 };

        // Cover every ancestor of a seen node: a seen node with a seen descendant is split.
        for &(poly, node, _) in &self.seen {
            let mut a = node;
            while let Some(parent) = a.parent() {
                let ga = hierarchy.global_index(poly, parent);
                if self.cover_stamp[ga] == epoch {
                    break; // this ancestor chain is already covered
                }
                self.cover_stamp[ga] = epoch;
                a = parent;
            }
        }
        self.occlusion_candidates.clear();
        if self.gaps && variant != Variant::Hemicube {
            stats.fill_ins += self.link_gaps(readback, shot, hierarchy, scene);
        }

        // A split node may be covered wholly by seen descendants, leaving it no fill-in: its
        // pixels then go to those descendants (by area), coarse to fine, before any link is
        // made (split nodes are few: the others skip this).
        let mut split: Vec<(usize, NodeId, usize)> = self
            .seen
            .iter()
            .copied()
            .filter(|&(_, _, g)| self.cover_stamp[g] == epoch)
            .collect();
        split.sort_by_key(|&(_, node, _)| node.level);
        let mut seen_below = Vec::new();
        for &(poly, node, g) in &split {
            seen_below.clear();
            let mut has_fill = false;
            let mut stack: Vec<NodeId> = node.children().to_vec();
            while let Some(c) = stack.pop() {
                let gc = hierarchy.global_index(poly, c);
                if self.seen_stamp[gc] == epoch {
                    seen_below.push(gc);
                } else if self.cover_stamp[gc] == epoch {
                    stack.extend(c.children());
                } else if hierarchy.area_at(gc) > 0.0 {
                    has_fill = true;
                    break;
                }
            }
            if has_fill {
                continue;
            }
            let below: f64 = seen_below.iter().map(|&gc| hierarchy.area_at(gc)).sum();
            if below > 0.0 {
                let share = self.pixel_sum[g] / below;
                for &gc in &seen_below {
                    self.pixel_sum[gc] += share * hierarchy.area_at(gc);
                }
                self.pixel_sum[g] = 0.0;
            }
        }
        let mut fill = Vec::new();
        for i in 0..self.seen.len() {
            let (poly, node, g) = self.seen[i];
            let gap = self.gap_stamp[g] == epoch;
            let partial = !gap
                && occlusion
                && variant.needs_occlusion()
                && match self.occlusion_candidates.get(i) {
                    Some(&mask) => self.any_untouched(poly, node, mask, hierarchy),
                    None => self.partially_occluded(poly, node, shot, hierarchy, scene),
                };
            if partial {
                stats.partial += 1;
            }
            let choose = |pixel_ff: f64, analytic_ff: f64| match variant {
                Variant::Hemicube => pixel_ff,
                Variant::Analytic => analytic_ff,
                Variant::Hybrid if partial => pixel_ff,
                Variant::HybridClamp if partial => pixel_ff.min(analytic_ff),
                Variant::Hybrid | Variant::HybridClamp => analytic_ff,
            };
            if self.cover_stamp[g] != epoch {
                // The usual case: nothing finer of this node was seen.
                let node_area = hierarchy.area(poly, node);
                let pixel_ff = self.pixel_sum[g] * shot.area / node_area;
                let analytic_ff = f64::from(self.analytic[g]).max(0.0);
                // A polygon's root smaller than the pixels that see it is hit by a pixel centre
                // in only some shots, so its analytic value, delivered only then, is low on
                // average by that chance; the pixel count is right on average. Its expected
                // pixels: its solid-angle share (F_ana A_node / A_shooter) over the mean delta
                // form factor of the pixels that saw it.
                let sub_pixel =
                    variant.needs_occlusion() && node.level == 0 && !gap && !partial && {
                        let mean_delta = self.pixel_sum[g] / f64::from(self.pixel_count[g].max(1));
                        analytic_ff * node_area / shot.area < SUB_PIXEL * mean_delta
                    };
                let form_factor = if sub_pixel {
                    pixel_ff
                } else {
                    choose(pixel_ff, analytic_ff)
                };
                links.push(Link {
                    polygon: poly,
                    node,
                    form_factor,
                    pixel_ff,
                    analytic_ff,
                    partial,
                    fill_in: gap,
                });
                continue;
            }
            // Some pixels showed this node and others, nearer, its descendants (the mip level
            // varies across the polygon). Finest wins: the descendants keep their own links,
            // and this node's pixels go to the rest of its area, the maximal sub-nodes that hold
            // no seen descendant. Their analytic values are taken at their own centres with the
            // f64 twin (the shader evaluated only this node's centre), so a far coarse node no
            // longer stands for the near floor under a light.
            stats.merged += 1;
            fill.clear();
            let mut stack: Vec<NodeId> = node.children().to_vec();
            while let Some(c) = stack.pop() {
                let gc = hierarchy.global_index(poly, c);
                if self.seen_stamp[gc] == epoch {
                    continue; // its own link (and its own split, if any)
                }
                if self.cover_stamp[gc] == epoch {
                    stack.extend(c.children());
                } else {
                    fill.push(c);
                }
            }
            let polygon = &scene.polygons[poly];
            let fill_area: f64 = fill.iter().map(|&c| hierarchy.area(poly, c)).sum();
            if fill_area <= 0.0 {
                continue; // its pixels went to its seen descendants above
            }
            for &c in &fill {
                stats.fill_ins += 1;
                let pixel_ff = if fill_area > 0.0 {
                    self.pixel_sum[g] * shot.area / fill_area
                } else {
                    0.0
                };
                let x = c.centre(polygon);
                let analytic_ff = match &self.acos_table {
                    None => point_to_polygon(x, polygon.normal, &shot.corners),
                    Some(t) => point_to_polygon_table(x, polygon.normal, &shot.corners, t),
                }
                .max(0.0);
                links.push(Link {
                    polygon: poly,
                    node: c,
                    form_factor: choose(pixel_ff, analytic_ff),
                    pixel_ff,
                    analytic_ff,
                    partial,
                    fill_in: true,
                });
            }
        }
        for l in links.iter() {
            stats.links_by_level[usize::from(l.node.level).min(LINK_LEVELS - 1)] += 1;
        }
        if self.refine > 0 && variant != Variant::Hemicube {
            stats.refined = self.refine_links(readback, shot, hierarchy, scene, links);
        }
        stats
    }

    /// Replaces each link that sees its node whole by links to finer nodes where the analytic
    /// factor varies across it. The mip selection links a receiver at the pixels' scale, and a
    /// link is valued at its node's centre and later pushed down as a constant: over a
    /// gradient (a block's face lit from the floor, seen at a grazing angle and so linked
    /// coarse) that leaves a step at every node boundary. A node whose children's factors (the
    /// f64 twin at their centres) differ by more than [`REFINE_SPREAD`] of their mean is
    /// received at its children instead, each with its own value, and so on down, at most
    /// `self.refine` levels below the link and never below its polygon's depth. Only links
    /// whose value is the analytic one (not partially occluded), on a receiver that reflects,
    /// and a node is split only when every child's centre projects to a pixel that nothing
    /// hides it behind: visibility stays what the pixels saw. Returns how many links were
    /// replaced.
    fn refine_links(
        &mut self,
        readback: &Readback<'_>,
        shot: &Shot,
        h: &Hierarchy,
        scene: &Scene,
        links: &mut Vec<Link>,
    ) -> usize {
        let shooter_diagonal = (shot.corners[2] - shot.corners[0])
            .length()
            .max((shot.corners[3] - shot.corners[1]).length());
        let refiner = Refiner {
            levels: self.refine,
            acos_table: self.acos_table.as_ref(),
            readback,
            faces: face_matrices(shot),
            shot,
            shooter_diagonal,
            h,
            scene,
        };
        // Contiguous ranges of the links, one a thread, merged in the links' order: the
        // result does not depend on how many threads ran.
        let parts = par::ranges(
            links.len(),
            self.refine_threads,
            self.refine_parallel_from,
            |r| refiner.range(&links[r.clone()], r.start),
        );
        let mut replaced = 0;
        for part in parts {
            for (i, range) in part.replaced {
                replaced += 1;
                links[i] = part.links[range.start];
                links.extend_from_slice(&part.links[range.start + 1..range.end]);
            }
        }
        replaced
    }

    /// Links the gaps (module doc): untouched same-level neighbours of the seen nodes that face
    /// the shooter and whose centres' pixels show their own polygon. Each becomes a seen node
    /// with no pixels and the f64 twin's analytic value at its centre; their ancestors are
    /// covered. Returns how many. One pass: a gap found does not look for further gaps.
    fn link_gaps(
        &mut self,
        readback: &Readback<'_>,
        shot: &Shot,
        h: &Hierarchy,
        scene: &Scene,
    ) -> usize {
        let epoch = self.epoch;
        let mut faces = None;
        let mut found = 0;
        let before = self.seen.len();
        self.occlusion_candidates.resize(before, 0);
        for i in 0..before {
            let (poly, node, _) = self.seen[i];
            if node.level == 0 {
                continue;
            }
            let polygon = &scene.polygons[poly];
            for (k, m) in NEIGHBOURS
                .iter()
                .enumerate()
                .filter_map(|(k, &d)| Some((k, neighbour(node, d)?)))
            {
                if self.touched(poly, m, h) {
                    continue;
                }
                let c = m.centre(polygon);
                if !faces_shooter(polygon, c, shot) {
                    continue;
                }
                self.occlusion_candidates[i] |= 1 << k;
                let gm = h.global_index(poly, m);
                if h.area_at(gm) <= 0.0 {
                    continue;
                }
                let faces = faces.get_or_insert_with(|| face_matrices(shot));
                if !shown_unhidden(readback, faces, shot, scene, poly, c) {
                    continue;
                }
                let analytic = match &self.acos_table {
                    None => point_to_polygon(c, polygon.normal, &shot.corners),
                    Some(t) => point_to_polygon_table(c, polygon.normal, &shot.corners, t),
                };
                self.seen_stamp[gm] = epoch;
                self.gap_stamp[gm] = epoch;
                self.pixel_sum[gm] = 0.0;
                self.analytic[gm] = analytic as f32;
                self.seen.push((poly, m, gm));
                let mut a = m;
                while let Some(parent) = a.parent() {
                    let ga = h.global_index(poly, parent);
                    if self.cover_stamp[ga] == epoch {
                        break;
                    }
                    self.cover_stamp[ga] = epoch;
                    a = parent;
                }
                found += 1;
            }
        }
        found
    }

    /// A same-level neighbour faces the shooter and nothing of it was seen.
    fn partially_occluded(
        &self,
        poly: usize,
        node: NodeId,
        shot: &Shot,
        h: &Hierarchy,
        scene: &Scene,
    ) -> bool {
        let polygon = &scene.polygons[poly];
        same_level_neighbours(node)
            .any(|m| faces_shooter(polygon, m.centre(polygon), shot) && !self.touched(poly, m, h))
    }

    /// [`Decoder::partially_occluded`] from the neighbours `mask` names, the ones that faced
    /// the shooter and were untouched when the gaps were looked for: one of them is untouched
    /// still.
    fn any_untouched(&self, poly: usize, node: NodeId, mask: u8, h: &Hierarchy) -> bool {
        NEIGHBOURS.iter().enumerate().any(|(k, &d)| {
            mask & (1 << k) != 0 && neighbour(node, d).is_some_and(|m| !self.touched(poly, m, h))
        })
    }

    /// The node, an ancestor or a descendant was seen this shot.
    #[inline]
    fn touched(&self, poly: usize, node: NodeId, h: &Hierarchy) -> bool {
        let g = h.global_index(poly, node);
        if self.seen_stamp[g] == self.epoch || self.cover_stamp[g] == self.epoch {
            return true;
        }
        let mut a = node;
        while let Some(parent) = a.parent() {
            if self.seen_stamp[h.global_index(poly, parent)] == self.epoch {
                return true;
            }
            a = parent;
        }
        false
    }
}

/// The directions of a node's same-level neighbours, in the order they are tried.
const NEIGHBOURS: [(i64, i64); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// The same-level neighbour of `node` in direction `(dx, dy)`, if it lies inside its polygon's
/// square.
fn neighbour(node: NodeId, (dx, dy): (i64, i64)) -> Option<NodeId> {
    let n = 1i64 << node.level;
    let (nx, ny) = (i64::from(node.x) + dx, i64::from(node.y) + dy);
    (nx >= 0 && ny >= 0 && nx < n && ny < n).then(|| NodeId::new(node.level, nx as u32, ny as u32))
}

/// The up to four same-level neighbours of `node` inside its polygon's square.
fn same_level_neighbours(node: NodeId) -> impl Iterator<Item = NodeId> {
    NEIGHBOURS
        .into_iter()
        .filter_map(move |d| neighbour(node, d))
}

/// `polygon` crosses the segment from `eye` to `c`, short of `c` (it hides `c`): the segment
/// meets its plane strictly between the two, inside its outline (a convex polygon; a point
/// on its outline counts as inside).
fn blocks(polygon: &Polygon, eye: DVec3, c: DVec3) -> bool {
    let n = polygon.normal;
    let d = c - eye;
    let denom = n.dot(d);
    if denom == 0.0 {
        return false;
    }
    let t = n.dot(polygon.corners[0] - eye) / denom;
    // A plane through `c` itself (a polygon meeting the node's at an edge) does not hide it.
    if !(t > 0.0 && t < 1.0 - 1e-9) {
        return false;
    }
    let p = eye + t * d;
    let k = &polygon.corners;
    let scale = (k[2] - k[0]).length_squared().max(f64::MIN_POSITIVE);
    (0..4).all(|e| {
        let (a, b) = (k[e], k[(e + 1) % 4]);
        (b - a).cross(p - a).dot(n) >= -1e-9 * scale
    })
}

/// The pixel that point `c` of polygon `poly` projects to shows `poly`, or another polygon
/// that does not lie between the shooter and `c` (one meeting `poly` at an edge, seen past it
/// by the pixel's centre ray): nothing in the read-back hides `c` at the pixels' scale.
fn shown_unhidden(
    readback: &Readback<'_>,
    faces: &[glam::DMat4; 5],
    shot: &Shot,
    scene: &Scene,
    poly: usize,
    c: DVec3,
) -> bool {
    let Some((px, py)) = pixel_of_direction_in(faces, readback.res, c - shot.centre) else {
        return false;
    };
    let width = 3 * readback.res as usize;
    match whole(readback.pixels[py as usize * width + px as usize][0]) {
        Some(id) if id == poly as u32 + 1 => true,
        Some(id) if id > 0 && (id as usize) <= scene.polygons.len() => {
            !blocks(&scene.polygons[id as usize - 1], shot.centre, c)
        }
        // Nothing, or a back face.
        _ => false,
    }
}

/// The differential-area factor `cos_r cos_s / r^2` from a point `x` with normal `n` to the
/// shooter, up to the shooter's constant area over pi; `None` within [`FAR_DIAGONALS`] of its
/// diagonal, where either cosine is not positive, or where the shooter's corners lie at
/// heights above the tangent plane at `x` that differ by more than a factor of 2 (a shooter
/// near that plane, or reaching behind it): there `cos_r` varies across the shooter and the
/// exact factor follows no point's cosines. Refined with the ratio there, the Cornell box's
/// corner of the ceiling and the green wall came out 12-23 % dark at `R = 512` (lit RMS 1.86 %
/// against 1.42 % with this rule).
fn far_factor(x: DVec3, n: DVec3, shot: &Shot, shooter_diagonal: f64) -> Option<f64> {
    let v = shot.centre - x;
    let r2 = v.length_squared();
    let heights = shot.corners.map(|c| n.dot(c - x));
    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &h| {
            (lo.min(h), hi.max(h))
        });
    if r2 <= (FAR_DIAGONALS * shooter_diagonal).powi(2) || lo <= 0.5 * hi {
        return None;
    }
    differential_area(v, r2, n, shot.normal, 1.0)
}

/// Links at or above this many are refined on several threads ([`Decoder::refine_links`]).
pub const REFINE_PARALLEL_FROM: usize = 2048;

/// What [`Decoder::refine_links`] reads, shared by its threads.
struct Refiner<'a> {
    levels: u8,
    acos_table: Option<&'a AcosTable>,
    readback: &'a Readback<'a>,
    faces: [glam::DMat4; 5],
    shot: &'a Shot,
    shooter_diagonal: f64,
    h: &'a Hierarchy,
    scene: &'a Scene,
}

/// One range's refined links: per link replaced, its index and its replacements' range in
/// `links`.
struct Refined {
    replaced: Vec<(usize, std::ops::Range<usize>)>,
    links: Vec<Link>,
}

impl Refiner<'_> {
    /// Refines `links`, the links from index `offset` on ([`Decoder::refine_links`]).
    fn range(&self, links: &[Link], offset: usize) -> Refined {
        let mut result = Refined {
            replaced: Vec::new(),
            links: Vec::new(),
        };
        let mut stack: Vec<(NodeId, f64)> = Vec::new();
        let mut out: Vec<Link> = Vec::new();
        for (k, &l) in links.iter().enumerate() {
            let depth = self.h.depth(l.polygon);
            let polygon = &self.scene.polygons[l.polygon];
            if l.partial
                || l.node.level >= depth
                || l.form_factor <= 0.0
                || l.form_factor != l.analytic_ff
                || polygon.reflectance == [0.0; 3]
            {
                continue;
            }
            let bottom = (l.node.level + self.levels).min(depth);
            out.clear();
            stack.clear();
            stack.push((l.node, l.form_factor));
            while let Some((node, f)) = stack.pop() {
                let centre = node.centre(polygon);
                let split = node.level < bottom
                    && may_vary(node, centre, polygon, self.shot, self.shooter_diagonal)
                    && {
                        let children = node.children();
                        // Far from the shooter each child's value is the node's times the ratio
                        // of their differential-area factors (a few flops, no angles; the
                        // ratio's error falls as the square of shooter size over distance).
                        let far =
                            far_factor(centre, polygon.normal, self.shot, self.shooter_diagonal);
                        let fc = children.map(|c| {
                            if self.h.area(l.polygon, c) <= 0.0 {
                                return None;
                            }
                            let x = c.centre(polygon);
                            let v = match far.and_then(|d| {
                                far_factor(x, polygon.normal, self.shot, self.shooter_diagonal)
                                    .map(|dc| f * dc / d)
                            }) {
                                Some(v) => v,
                                None => match self.acos_table {
                                    None => point_to_polygon(x, polygon.normal, &self.shot.corners),
                                    Some(t) => point_to_polygon_table(
                                        x,
                                        polygon.normal,
                                        &self.shot.corners,
                                        t,
                                    ),
                                },
                            };
                            Some((c, x, v.max(0.0)))
                        });
                        let values = fc.iter().flatten().map(|&(_, _, v)| v);
                        let (lo, hi, sum, n) = values
                            .fold((f64::INFINITY, 0.0f64, 0.0, 0), |(lo, hi, sum, n), v| {
                                (lo.min(v), hi.max(v), sum + v, n + 1)
                            });
                        let varies = n > 0 && hi - lo > REFINE_SPREAD * sum / f64::from(n);
                        let visible = varies
                            && fc.iter().flatten().all(|&(_, x, _)| {
                                shown_unhidden(
                                    self.readback,
                                    &self.faces,
                                    self.shot,
                                    self.scene,
                                    l.polygon,
                                    x,
                                )
                            });
                        if visible {
                            stack.extend(fc.iter().flatten().map(|&(c, _, v)| (c, v)));
                        }
                        visible
                    };
                if !split {
                    out.push(Link {
                        node,
                        form_factor: f,
                        analytic_ff: f,
                        fill_in: l.fill_in || node != l.node,
                        ..l
                    });
                }
            }
            if out.len() > 1 {
                let first = result.links.len();
                result.links.extend_from_slice(&out);
                result
                    .replaced
                    .push((offset + k, first..result.links.len()));
            }
        }
        result
    }
}

/// Beyond this many shooter diagonals a child's value comes from the differential-area ratio
/// (the factor itself is within 4-7 % of the exact one at 2, the ratio of two much closer).
const FAR_DIAGONALS: f64 = 2.0;

/// Whether the analytic factor to the shooter may vary by [`REFINE_SPREAD`] across `node`
/// (centred at `centre`):
/// false only where the differential-area estimate of its relative variation,
/// `s / r * (2 + tan theta_r + tan theta_s)` over the node's diagonal `s` at distance `r`,
/// is below it, and the shooter is farther than two of its diagonals (nearer, the factor of
/// a point is not a differential area's). A cheap test ahead of the four evaluations.
fn may_vary(
    node: NodeId,
    centre: DVec3,
    polygon: &Polygon,
    shot: &Shot,
    shooter_diagonal: f64,
) -> bool {
    let c = node.corners(polygon);
    let s = (c[2] - c[0]).length().max((c[3] - c[1]).length());
    let v = shot.centre - centre;
    let r = v.length();
    if r <= 2.0 * shooter_diagonal {
        return true;
    }
    let cos_r = polygon.normal.dot(v) / r;
    let cos_s = -shot.normal.dot(v) / r;
    if cos_r <= 0.05 || cos_s <= 0.05 {
        return true;
    }
    let tan = |c: f64| (1.0 - c * c).max(0.0).sqrt() / c;
    s / r * (2.0 + tan(cos_r) + tan(cos_s)) > REFINE_SPREAD
}

/// A point `c` of `polygon` is in front of the shooter and the shooter in front of it.
fn faces_shooter(polygon: &Polygon, c: DVec3, shot: &Shot) -> bool {
    (c - shot.centre).dot(shot.normal) > 0.0 && polygon.normal.dot(shot.centre - c) > 0.0
}

#[cfg(test)]
#[path = "decode_tests.rs"]
mod tests;
