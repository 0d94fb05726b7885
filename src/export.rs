//! `miprad export`: the solved mesh as glTF 2.0 binary (`.glb`), one mesh and one node per
//! object, named after it. No device is needed.
//!
//! Each polygon (as cut, so the pieces of a long quad are separate polygons) is triangulated
//! as the rasteriser draws it ([`Polygon::triangles`]): a triangle as itself, a quad as
//! `0 1 2, 0 2 3`, a polygon with stitched T-junction points as a fan from its centre over its
//! outline ([`Polygon::outline`]). Its vertices are shared by its triangles, not across
//! polygons: radiance is discontinuous at polygon edges, as in the renderer.
//!
//! Per vertex, the radiance `B / pi` is the renderer's reconstruction at that point
//! (`shaders/view.frag`, [`reconstruct`]): bilinear between the centres of the polygon's
//! nodes at its atlas tile level (its depth unless the atlas is capped, [`Atlas::new`] with
//! the atlas's own limits), constant over the outer half node. A vertex's parameter is exact:
//! corners are the parameter square's corners, stitches and the fan centre follow from the
//! edge they lie on and `(1/2, 1/2)`. A triangle's apex, where the bilinear map collapses the
//! edge `v = 1` to a point, takes the reconstruction's mean along that edge (the mean of the
//! tile's top row), where the renderer's value depends on the direction of approach.
//!
//! Attributes: `POSITION` (f32, scene units), `NORMAL` (the polygon's), `COLOR_0` = the
//! radiance times `2^EV` clamped to `[0, 1]` (glTF colours are linear but must lie in
//! `[0, 1]`; the clamp saturates the light), and `_RADIANCE`, the unclamped linear radiance
//! (f32 RGB, W/(m^2 sr)). The one material is white and unlit (`KHR_materials_unlit`), so a
//! viewer shows `COLOR_0` as it is rather than lighting it again.

use crate::atlas::{Atlas, MAX_ATLAS_SIDE, MAX_ATLAS_TEXELS};
use crate::error::{Error, Result};
use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::node::NodeId;
use crate::scene::{Polygon, Rgb, Scene};
use glam::DVec3;
use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;

/// Where a vertex lies in its polygon's parameter square.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Param {
    /// At `(u, v)`.
    Uv(f64, f64),
    /// At a triangle's apex, the image of the whole edge `v = 1`.
    Apex,
}

/// One polygon as drawn: vertices with their parameters, and triangles indexing them.
#[derive(Clone, Debug, PartialEq)]
pub struct PolygonMesh {
    pub vertices: Vec<(DVec3, Param)>,
    pub triangles: Vec<[u32; 3]>,
}

/// The parameter of corner `k` of `p`.
fn corner_param(p: &Polygon, k: usize) -> Param {
    match (p.sides, k) {
        (_, 0) => Param::Uv(0.0, 0.0),
        (_, 1) => Param::Uv(1.0, 0.0),
        (3, _) => Param::Apex,
        (_, 2) => Param::Uv(1.0, 1.0),
        _ => Param::Uv(0.0, 1.0),
    }
}

/// The parameter of the point a fraction `t` along edge `k` (corner `k` to corner `k + 1`):
/// the bilinear map is linear along each edge. A triangle's last edge runs from the apex
/// down the edge `u = 0`.
fn edge_param(p: &Polygon, k: usize, t: f64) -> Param {
    match (p.sides, k) {
        (_, 0) => Param::Uv(t, 0.0),
        (_, 1) => Param::Uv(1.0, t),
        (3, _) | (_, 3) => Param::Uv(0.0, 1.0 - t),
        _ => Param::Uv(1.0 - t, 1.0),
    }
}

/// `p` as the rasteriser draws it (the same triangles as [`Polygon::triangles`], indexed).
pub fn polygon_mesh(p: &Polygon) -> PolygonMesh {
    let n = usize::from(p.sides);
    if p.stitches.is_empty() {
        let vertices = (0..n).map(|k| (p.corners[k], corner_param(p, k))).collect();
        let triangles = if n == 3 {
            vec![[0, 1, 2]]
        } else {
            vec![[0, 1, 2], [0, 2, 3]]
        };
        return PolygonMesh {
            vertices,
            triangles,
        };
    }
    // The outline with each point's parameter.
    let outline = p.outline_points();
    let m = outline.len() as u32;
    let mut vertices = vec![(p.centre(), Param::Uv(0.5, 0.5))];
    vertices.extend(outline.iter().map(|o| {
        let param = if o.t == 0.0 {
            corner_param(p, o.edge)
        } else {
            edge_param(p, o.edge, o.t)
        };
        (o.point, param)
    }));
    let triangles = (0..m).map(|i| [0, 1 + i, 1 + (i + 1) % m]).collect();
    PolygonMesh {
        vertices,
        triangles,
    }
}

/// The renderer's reconstruction of `B` on polygon `p` at `param`, from its nodes at `level`
/// (the CPU twin of `shaders/view.frag`'s bilinear branch, in f64).
pub fn reconstruct(h: &Hierarchy, p: usize, level: u8, param: Param) -> Rgb {
    let n = 1u32 << level;
    let texel = |i: u32, j: u32| h.radiosity(p, NodeId::new(level, i, j));
    let (u, v) = match param {
        Param::Uv(u, v) => (u.clamp(0.0, 1.0), v.clamp(0.0, 1.0)),
        Param::Apex => {
            // The mean along the edge v = 1 of a function linear between texel centres and
            // constant over the outer half texels: the mean of the top row.
            let mut s = [0.0; 3];
            for i in 0..n {
                let t = texel(i, n - 1);
                for k in 0..3 {
                    s[k] += t[k];
                }
            }
            return s.map(|x| x / f64::from(n));
        }
    };
    let axis = |x: f64| {
        let s = (x * f64::from(n) - 0.5).clamp(0.0, f64::from(n - 1));
        let i0 = (s.floor() as u32).min(n.saturating_sub(2));
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, s - f64::from(i0))
    };
    let (i0, i1, wu) = axis(u);
    let (j0, j1, wv) = axis(v);
    let (r00, r10, r01, r11) = (texel(i0, j0), texel(i1, j0), texel(i0, j1), texel(i1, j1));
    std::array::from_fn(|k| {
        let a = r00[k] + (r10[k] - r00[k]) * wu;
        let b = r01[k] + (r11[k] - r01[k]) * wu;
        a + (b - a) * wv
    })
}

/// The tile level of each polygon in the renderer's atlas (with the atlas's own limits).
pub fn tile_levels(h: &Hierarchy) -> Result<Vec<u8>> {
    let depths: Vec<u8> = (0..h.polygon_count()).map(|p| h.depth(p)).collect();
    let atlas = Atlas::new(&depths, MAX_ATLAS_TEXELS, MAX_ATLAS_SIDE)?;
    Ok(atlas.tiles.iter().map(|t| t.level).collect())
}

/// What an export wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExportStats {
    pub meshes: usize,
    pub vertices: usize,
    pub triangles: usize,
    /// Vertices whose `COLOR_0` was clamped in some channel.
    pub clamped: usize,
}

/// One object's arrays.
#[derive(Default)]
struct ObjectArrays {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    colours: Vec<[f32; 3]>,
    radiance: Vec<[f32; 3]>,
    indices: Vec<u32>,
}

fn f32x3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Appends `data` to `bin` and records a buffer view of it.
fn push_view<T: Copy>(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    data: &[T],
    target: json::buffer::Target,
    bytes_of: impl Fn(&T, &mut Vec<u8>),
) -> json::Index<json::buffer::View> {
    let offset = bin.len();
    for d in data {
        bytes_of(d, bin);
    }
    root.push(json::buffer::View {
        buffer: json::Index::new(0),
        byte_length: USize64::from(bin.len() - offset),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        name: None,
        target: Some(Valid(target)),
        extensions: Default::default(),
        extras: Default::default(),
    })
}

fn vec3_accessor(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    data: &[[f32; 3]],
    bounds: bool,
) -> json::Index<json::Accessor> {
    let view = push_view(
        root,
        bin,
        data,
        json::buffer::Target::ArrayBuffer,
        |v, b| v.iter().for_each(|x| b.extend_from_slice(&x.to_le_bytes())),
    );
    let (min, max) = if bounds {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in data {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (Some(serde_json::json!(lo)), Some(serde_json::json!(hi)))
    } else {
        (None, None)
    };
    root.push(json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(data.len()),
        component_type: Valid(json::accessor::GenericComponentType(
            json::accessor::ComponentType::F32,
        )),
        extensions: Default::default(),
        extras: Default::default(),
        type_: Valid(json::accessor::Type::Vec3),
        min,
        max,
        name: None,
        normalized: false,
        sparse: None,
    })
}

/// The scene's solved mesh as a `.glb` file's bytes (see the module doc), and what it holds.
/// `hierarchy` must be pushed ([`Hierarchy::push_pull_all`]).
pub fn glb(
    scene: &Scene,
    hierarchy: &Hierarchy,
    exposure_ev: f64,
) -> Result<(Vec<u8>, ExportStats)> {
    if hierarchy.polygon_count() != scene.polygons.len() {
        return Err(Error::Mismatch(format!(
            "the hierarchy has {} polygons, the scene {}",
            hierarchy.polygon_count(),
            scene.polygons.len()
        )));
    }
    let levels = tile_levels(hierarchy)?;
    let scale = exposure_ev.exp2();
    let mut stats = ExportStats::default();
    let mut objects: BTreeMap<usize, ObjectArrays> = BTreeMap::new();
    for (p, poly) in scene.polygons.iter().enumerate() {
        let o = objects.entry(poly.object).or_default();
        let mesh = polygon_mesh(poly);
        let base = o.positions.len() as u32;
        let normal = f32x3(poly.normal);
        for &(pos, param) in &mesh.vertices {
            let b = reconstruct(hierarchy, p, levels[p], param);
            let l = b.map(|x| x / PI);
            let c = l.map(|x| (x * scale).clamp(0.0, 1.0));
            if (0..3).any(|k| c[k] != l[k] * scale) {
                stats.clamped += 1;
            }
            o.positions.push(f32x3(pos));
            o.normals.push(normal);
            o.colours.push(c.map(|x| x as f32));
            o.radiance.push(l.map(|x| x as f32));
        }
        for t in &mesh.triangles {
            o.indices.extend(t.iter().map(|i| base + i));
        }
        stats.vertices += mesh.vertices.len();
        stats.triangles += mesh.triangles.len();
    }

    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(format!("miprad {}", env!("CARGO_PKG_VERSION"))),
            ..Default::default()
        },
        extensions_used: vec!["KHR_materials_unlit".into()],
        ..Default::default()
    };
    let material = root.push(json::Material {
        name: Some("radiance (unlit)".into()),
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(1.0),
            ..Default::default()
        },
        // Other gltf-json features, which another crate in the tree may enable, add fields.
        #[allow(clippy::needless_update)]
        extensions: Some(json::extensions::material::Material {
            unlit: Some(json::extensions::material::Unlit {}),
            ..Default::default()
        }),
        ..Default::default()
    });
    let mut bin = Vec::new();
    let mut nodes = Vec::new();
    for (object, a) in &objects {
        let name = scene
            .objects
            .get(*object)
            .cloned()
            .unwrap_or_else(|| format!("object {object}"));
        let position = vec3_accessor(&mut root, &mut bin, &a.positions, true);
        let normal = vec3_accessor(&mut root, &mut bin, &a.normals, false);
        let colour = vec3_accessor(&mut root, &mut bin, &a.colours, false);
        let radiance = vec3_accessor(&mut root, &mut bin, &a.radiance, false);
        let view = push_view(
            &mut root,
            &mut bin,
            &a.indices,
            json::buffer::Target::ElementArrayBuffer,
            |i, b| b.extend_from_slice(&i.to_le_bytes()),
        );
        let indices = root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(a.indices.len()),
            component_type: Valid(json::accessor::GenericComponentType(
                json::accessor::ComponentType::U32,
            )),
            extensions: Default::default(),
            extras: Default::default(),
            type_: Valid(json::accessor::Type::Scalar),
            min: None,
            max: None,
            name: None,
            normalized: false,
            sparse: None,
        });
        let mut attributes = BTreeMap::new();
        attributes.insert(Valid(json::mesh::Semantic::Positions), position);
        attributes.insert(Valid(json::mesh::Semantic::Normals), normal);
        attributes.insert(Valid(json::mesh::Semantic::Colors(0)), colour);
        attributes.insert(
            Valid(json::mesh::Semantic::Extras("RADIANCE".into())),
            radiance,
        );
        let mesh = root.push(json::Mesh {
            name: Some(name.clone()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                indices: Some(indices),
                material: Some(material),
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
                extensions: Default::default(),
                extras: Default::default(),
            }],
            weights: None,
            extensions: Default::default(),
            extras: Default::default(),
        });
        nodes.push(root.push(json::Node {
            name: Some(name),
            mesh: Some(mesh),
            ..Default::default()
        }));
        stats.meshes += 1;
    }
    root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        name: None,
        uri: None,
        extensions: Default::default(),
        extras: Default::default(),
    });
    let scene_index = root.push(json::Scene {
        name: Some(scene.name.clone()),
        nodes,
        extensions: Default::default(),
        extras: Default::default(),
    });
    root.scene = Some(scene_index);
    let text =
        json::serialize::to_vec(&root).map_err(|e| Error::Mismatch(format!("glTF JSON: {e}")))?;
    Ok((container(&text, &bin), stats))
}

/// The GLB container: a 12-byte header, the JSON chunk padded with spaces and the BIN chunk
/// padded with zeros, each to a multiple of 4 bytes.
pub fn container(json_text: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |n: usize| n.div_ceil(4) * 4;
    let (jl, bl) = (pad(json_text.len()), pad(bin.len()));
    let total = 12 + 8 + jl + if bin.is_empty() { 0 } else { 8 + bl };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(jl as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json_text);
    out.resize(20 + jl, b' ');
    if !bin.is_empty() {
        out.extend_from_slice(&(bl as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(bin);
        out.resize(total, 0);
    }
    out
}

/// Checks, before any work, that `path` ends in `.glb` and can be written.
pub fn check_export_path(path: &Path) -> Result<()> {
    let glb = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    if !glb {
        return Err(Error::Output {
            path: path.to_path_buf(),
            msg: "the export is glTF 2.0 binary: use a .glb name".into(),
        });
    }
    crate::output::check_writable(path)
}

/// Writes [`glb`] to `path` atomically.
pub fn write_glb(
    path: &Path,
    scene: &Scene,
    hierarchy: &Hierarchy,
    exposure_ev: f64,
) -> Result<ExportStats> {
    let (bytes, stats) = glb(scene, hierarchy, exposure_ev)?;
    crate::output::write_atomic(path, &bytes)?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radiosity::hierarchy::HierarchySettings;

    /// A grey polygon of object 0 from its corners.
    fn polygon(c: &[[f64; 3]]) -> Polygon {
        let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
        Polygon::new(&c, [0.5; 3], [0.0; 3], 0)
    }

    fn param_point(p: &Polygon, param: Param) -> DVec3 {
        match param {
            Param::Uv(u, v) => p.point(u, v),
            Param::Apex => p.corners[2],
        }
    }

    #[test]
    fn meshes_are_the_rasterisers_triangles_with_exact_parameters() {
        let quad = polygon(&[[0., 0., 0.], [2., 0., 0.], [1.8, 1.5, 0.], [0.1, 1.6, 0.]]);
        let mut stitched = quad.clone();
        stitched.stitches = vec![
            quad.point(0.25, 0.0),
            quad.point(0.75, 0.0),
            quad.point(1.0, 0.5),
            quad.point(0.4, 1.0),
            quad.point(0.0, 0.1),
        ];
        let tri = polygon(&[[0., 0., 1.], [1., 0., 1.], [0.2, 1., 1.]]);
        let mut stitched_tri = tri.clone();
        stitched_tri.stitches = vec![
            0.5 * (tri.corners[1] + tri.corners[2]),
            0.3 * tri.corners[2] + 0.7 * tri.corners[0],
        ];
        for p in [&quad, &stitched, &tri, &stitched_tri] {
            let m = polygon_mesh(p);
            let drawn: Vec<[DVec3; 3]> = m
                .triangles
                .iter()
                .map(|t| t.map(|i| m.vertices[i as usize].0))
                .collect();
            assert_eq!(drawn, p.triangles());
            for &(pos, param) in &m.vertices {
                // The parameter maps back onto the vertex (1e-12: a few products of rounding).
                let q = param_point(p, param);
                assert!((q - pos).length() < 1e-12, "{pos} at {param:?} maps to {q}");
            }
        }
        assert_eq!(polygon_mesh(&stitched).vertices.len(), 1 + 4 + 5);
        assert!(polygon_mesh(&tri)
            .vertices
            .iter()
            .any(|v| v.1 == Param::Apex));
    }

    /// A 4 x 4 tile with values that differ per texel: the reconstruction at texel centres is
    /// the texel, at the corners the corner texel, between centres the linear mix, and at the
    /// apex the top row's mean.
    #[test]
    fn reconstruction_is_the_view_shaders() {
        let p = polygon(&[[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]]);
        let scene = Scene::from_polygons("t", vec![p], vec!["o".into()]);
        let s = HierarchySettings {
            patch_size: 0.25,
            max_level: 10,
            shooter_size: 0.0,
            min_power_fraction: 0.0,
            strong_fraction: 0.0,
            near_fraction: 0.0,
            leave_out: false,
            max_aspect: 0.0,
        };
        let mut h = Hierarchy::new(&scene, &s).unwrap();
        assert_eq!(h.depth(0), 2);
        let value = |i: u32, j: u32| f64::from(1 + i + 4 * j);
        for j in 0..4 {
            for i in 0..4 {
                h.add_unpushed(
                    0,
                    NodeId::new(2, i, j),
                    [value(i, j), 2.0 * value(i, j), 0.0],
                );
            }
        }
        h.push_pull_all();
        let at = |u: f64, v: f64| reconstruct(&h, 0, 2, Param::Uv(u, v));
        assert_eq!(at(0.375, 0.625), [value(1, 2), 2.0 * value(1, 2), 0.0]);
        assert_eq!(at(0.0, 0.0)[0], value(0, 0));
        assert_eq!(at(1.0, 1.0)[0], value(3, 3));
        assert_eq!(at(0.05, 0.9)[0], value(0, 3));
        // Halfway between the centres of texels (1, 0) and (2, 0), at row 0's centre.
        assert_eq!(at(0.5, 0.125)[0], 0.5 * (value(1, 0) + value(2, 0)));
        let mean_top = (0..4).map(|i| value(i, 3)).sum::<f64>() / 4.0;
        assert_eq!(reconstruct(&h, 0, 2, Param::Apex)[0], mean_top);
        // A coarser level reads that level's pulled means.
        assert_eq!(
            reconstruct(&h, 0, 0, Param::Uv(0.3, 0.3))[0],
            h.radiosity(0, NodeId::ROOT)[0]
        );
    }

    #[test]
    fn the_container_is_aligned_and_sized() {
        let out = container(b"{\"a\":1}", &[1, 2, 3, 4, 5]);
        assert_eq!(&out[..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(out[8..12].try_into().unwrap()) as usize,
            out.len()
        );
        assert_eq!(out.len() % 4, 0);
        assert_eq!(u32::from_le_bytes(out[12..16].try_into().unwrap()), 8);
        assert_eq!(&out[16..20], b"JSON");
        assert_eq!(&out[20..28], b"{\"a\":1} ");
        assert_eq!(u32::from_le_bytes(out[28..32].try_into().unwrap()), 8);
        assert_eq!(&out[32..36], b"BIN\0");
        assert_eq!(&out[36..], &[1, 2, 3, 4, 5, 0, 0, 0]);
        assert!(check_export_path(Path::new("x.gltf")).is_err());
    }
}
