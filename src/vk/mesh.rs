//! The scene's triangles as both passes draw them: one vertex buffer holding every polygon's
//! triangles in order (a triangle as itself, a quad as `0 1 2` and `0 2 3`), each vertex its
//! position relative to an origin (f32 keeps relative precision at any scale) and its polygon
//! index. [`Vertex::BINDINGS`] and [`Vertex::ATTRIBUTES`] are the matching vertex input.

use super::memory::Buffer;
use super::Gpu;
use crate::error::Result;
use crate::scene::{DrawUnit, Polygon, Scene};
use ash::vk;
use glam::DVec3;

/// One vertex: position relative to the origin, and the polygon index.
#[repr(C)]
#[derive(Clone, Copy)]
pub(crate) struct Vertex {
    pos: [f32; 3],
    poly: u32,
}

impl Vertex {
    /// One interleaved stream at binding 0.
    pub(crate) const BINDINGS: [vk::VertexInputBindingDescription; 1] =
        [vk::VertexInputBindingDescription {
            binding: 0,
            stride: std::mem::size_of::<Vertex>() as u32,
            input_rate: vk::VertexInputRate::VERTEX,
        }];
    /// Location 0 the position, location 1 the polygon index.
    pub(crate) const ATTRIBUTES: [vk::VertexInputAttributeDescription; 2] = [
        vk::VertexInputAttributeDescription {
            location: 0,
            binding: 0,
            format: vk::Format::R32G32B32_SFLOAT,
            offset: 0,
        },
        vk::VertexInputAttributeDescription {
            location: 1,
            binding: 0,
            format: vk::Format::R32_UINT,
            offset: 12,
        },
    ];
}

/// `p - origin` in f32.
pub(crate) fn relative(p: DVec3, origin: DVec3) -> [f32; 3] {
    let r = p - origin;
    [r.x as f32, r.y as f32, r.z as f32]
}

/// The polygon's four corners relative to `origin` as std430 `vec4`s (w = 0).
pub(crate) fn corners_relative(p: &Polygon, origin: DVec3) -> [[f32; 4]; 4] {
    p.corners.map(|c| {
        let r = relative(c, origin);
        [r[0], r[1], r[2], 0.0]
    })
}

/// The uploaded vertex buffer and where each polygon's (or draw unit's) vertices are in it.
pub(crate) struct Mesh {
    /// Host-visible, `VERTEX_BUFFER` usage; bound at binding 0.
    pub buffer: Buffer,
    pub vertex_count: u32,
    /// Per polygon (or unit): its first vertex and vertex count.
    pub poly_vertices: Vec<(u32, u32)>,
}

impl Mesh {
    /// The triangles of `scene`'s polygons relative to `origin`, in a buffer named `what`
    /// (the index of each vertex: its polygon).
    pub(crate) fn new(gpu: &Gpu, what: &'static str, scene: &Scene, origin: DVec3) -> Result<Mesh> {
        Self::of(gpu, what, scene.polygons.iter(), origin)
    }

    /// The triangles of the scene's draw units ([`Scene::draw_units`]), each vertex indexed
    /// by its unit.
    pub(crate) fn units(
        gpu: &Gpu,
        what: &'static str,
        units: &[DrawUnit],
        origin: DVec3,
    ) -> Result<Mesh> {
        Self::of(gpu, what, units.iter().map(|u| &u.outline), origin)
    }

    fn of<'p>(
        gpu: &Gpu,
        what: &'static str,
        polygons: impl ExactSizeIterator<Item = &'p Polygon>,
        origin: DVec3,
    ) -> Result<Mesh> {
        let mut vertices = Vec::with_capacity(polygons.len() * 6);
        let mut poly_vertices = Vec::with_capacity(polygons.len());
        for (i, p) in polygons.enumerate() {
            let tris = p.triangles();
            poly_vertices.push((vertices.len() as u32, 3 * tris.len() as u32));
            for t in &tris {
                for &v in t {
                    vertices.push(Vertex {
                        pos: relative(v, origin),
                        poly: i as u32,
                    });
                }
            }
        }
        Ok(Mesh {
            buffer: Buffer::with_data(gpu, what, &vertices, vk::BufferUsageFlags::VERTEX_BUFFER)?,
            vertex_count: vertices.len() as u32,
            poly_vertices,
        })
    }
}
