//! The atlas the camera view samples: one square tile per polygon holding its finest nodes'
//! radiance, packed into one 2D image in Z order. Pure layout and contents, no Vulkan: the view
//! pass ([`crate::vk::view`]) uploads what [`Atlas::texels`] fills.

use crate::error::{Error, Result};
use crate::radiosity::hierarchy::Hierarchy;
use crate::radiosity::node::NodeId;
use crate::scene::{Rgb, Scene};
use std::f64::consts::PI;

/// Largest atlas, in texels: 2^24 RGBA32F texels are 256 MiB. Deeper polygons get tiles of a
/// coarser level (their pulled means) until the atlas fits; see [`Atlas::new`].
pub const MAX_ATLAS_TEXELS: u64 = 1 << 24;

/// Largest atlas side, whatever the device allows.
pub const MAX_ATLAS_SIDE: u32 = 16384;

/// Where polygon `p`'s tile lies in the atlas: texels `[x, x + 2^level) x [y, y + 2^level)`,
/// texel `(i, j)` holding node `(level, i, j)` (`i` along `u`, `j` along `v`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    pub x: u32,
    pub y: u32,
    /// The node level the tile holds: the polygon's depth unless the atlas had to be capped.
    pub level: u8,
}

impl Tile {
    pub fn size(&self) -> u32 {
        1 << self.level
    }
}

/// The tiles of all polygons packed into one 2D image.
#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    pub width: u32,
    pub height: u32,
    pub tiles: Vec<Tile>,
}

impl Atlas {
    /// Packs one tile of `2^depths[p]` texels a side per polygon into at most `max_texels`
    /// texels and `max_side` a side. While they do not fit, the tiles of the deepest level go
    /// one level coarser. Packing: tiles sorted by size, largest first, laid along a Z-order
    /// curve inside blocks of the largest tile's size, blocks in rows; power-of-two sizes in
    /// descending order leave no gap.
    pub fn new(depths: &[u8], max_texels: u64, max_side: u32) -> Result<Atlas> {
        let mut levels: Vec<u8> = depths.to_vec();
        loop {
            if let Some(atlas) = Self::pack(&levels, max_texels, max_side) {
                return Ok(atlas);
            }
            let deepest = levels.iter().copied().max().unwrap_or(0);
            if deepest == 0 {
                return Err(Error::DeviceLimit(format!(
                    "{} polygons do not fit in a {max_side}x{max_side} atlas of at most {max_texels} texels, one texel each",
                    levels.len()
                )));
            }
            for l in levels.iter_mut().filter(|l| **l == deepest) {
                *l -= 1;
            }
        }
    }

    fn pack(levels: &[u8], max_texels: u64, max_side: u32) -> Option<Atlas> {
        if levels.is_empty() {
            return Some(Atlas {
                width: 1,
                height: 1,
                tiles: Vec::new(),
            });
        }
        let total: u64 = levels.iter().map(|&l| 1u64 << (2 * u32::from(l))).sum();
        let top = u32::from(*levels.iter().max()?);
        let block = 1u64 << top;
        if total > max_texels || block > u64::from(max_side) {
            return None;
        }
        let block_texels = block * block;
        let blocks = total.div_ceil(block_texels);
        let cols = ((blocks as f64).sqrt().ceil() as u64).clamp(1, u64::from(max_side) / block);
        let rows = blocks.div_ceil(cols);
        if rows * block > u64::from(max_side) {
            return None;
        }
        let mut order: Vec<usize> = (0..levels.len()).collect();
        order.sort_by_key(|&p| std::cmp::Reverse(levels[p]));
        let mut tiles = vec![
            Tile {
                x: 0,
                y: 0,
                level: 0
            };
            levels.len()
        ];
        let mut cursor = 0u64;
        for p in order {
            let (b, inside) = (cursor / block_texels, cursor % block_texels);
            let (ix, iy) = morton_decode(inside);
            tiles[p] = Tile {
                x: ((b % cols) * block + ix) as u32,
                y: ((b / cols) * block + iy) as u32,
                level: levels[p],
            };
            cursor += 1u64 << (2 * u32::from(levels[p]));
        }
        Some(Atlas {
            width: (cols * block) as u32,
            height: (rows * block) as u32,
            tiles,
        })
    }

    /// The atlas contents: every tile texel the radiance `(B + rho * ambient) / pi` of its
    /// node, alpha 1; texels outside tiles 0.
    pub fn texels(
        &self,
        scene: &Scene,
        hierarchy: &Hierarchy,
        ambient: Option<Rgb>,
        out: &mut Vec<[f32; 4]>,
    ) {
        out.clear();
        out.resize(self.width as usize * self.height as usize, [0.0; 4]);
        for (p, (tile, poly)) in self.tiles.iter().zip(&scene.polygons).enumerate() {
            let n = tile.size();
            let add: Rgb = match ambient {
                Some(a) => std::array::from_fn(|k| poly.reflectance[k] * a[k]),
                None => [0.0; 3],
            };
            for j in 0..n {
                let row = (tile.y + j) as usize * self.width as usize + tile.x as usize;
                for i in 0..n {
                    let b = hierarchy.radiosity(p, NodeId::new(tile.level, i, j));
                    let l = |k: usize| ((b[k] + add[k]) / PI) as f32;
                    out[row + i as usize] = [l(0), l(1), l(2), 1.0];
                }
            }
        }
    }
}

/// `(x, y)` from a Z-order index: x from the even bits, y from the odd ones.
fn morton_decode(m: u64) -> (u64, u64) {
    let compact = |mut v: u64| {
        v &= 0x5555_5555_5555_5555;
        v = (v | (v >> 1)) & 0x3333_3333_3333_3333;
        v = (v | (v >> 2)) & 0x0F0F_0F0F_0F0F_0F0F;
        v = (v | (v >> 4)) & 0x00FF_00FF_00FF_00FF;
        v = (v | (v >> 8)) & 0x0000_FFFF_0000_FFFF;
        v = (v | (v >> 16)) & 0x0000_0000_FFFF_FFFF;
        v
    };
    (compact(m), compact(m >> 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atlas_tiles_are_disjoint_and_inside() {
        let depths = [7u8, 0, 3, 7, 5, 5, 1, 2, 0, 6];
        let a = Atlas::new(&depths, MAX_ATLAS_TEXELS, MAX_ATLAS_SIDE).unwrap();
        let mut used = vec![false; (a.width * a.height) as usize];
        for (t, &d) in a.tiles.iter().zip(&depths) {
            assert_eq!(t.level, d);
            assert!(
                t.x + t.size() <= a.width && t.y + t.size() <= a.height,
                "{t:?} in {}x{}",
                a.width,
                a.height
            );
            for j in t.y..t.y + t.size() {
                for i in t.x..t.x + t.size() {
                    let k = (j * a.width + i) as usize;
                    assert!(!used[k], "overlap at {i},{j}");
                    used[k] = true;
                }
            }
        }
        let total: u64 = depths.iter().map(|&d| 1u64 << (2 * d)).sum();
        assert!(
            u64::from(a.width * a.height) < 2 * total + (1 << 14),
            "wasteful: {}x{}",
            a.width,
            a.height
        );
    }

    #[test]
    fn atlas_caps_the_deepest_tiles() {
        // Two 2^10 tiles are 2^21 texels; a cap of 2^20 takes both to level 9.
        let a = Atlas::new(&[10, 10, 4], 1 << 20, MAX_ATLAS_SIDE).unwrap();
        assert_eq!(
            a.tiles.iter().map(|t| t.level).collect::<Vec<_>>(),
            vec![9, 9, 4]
        );
        // The side limit too.
        let a = Atlas::new(&[10], MAX_ATLAS_TEXELS, 256).unwrap();
        assert_eq!(a.tiles[0].level, 8);
        assert!(Atlas::new(&[0; 5], 4, 2).is_err());
    }
}
