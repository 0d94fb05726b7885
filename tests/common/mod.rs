//! Helpers shared by the integration tests: small scenes built in code and a validated device
//! (here), solving and shooting for the stability tests (`solving`), temporary directories and
//! the shipped scene's path (`paths`), the `miprad` binary as a user runs it (`binary`), and
//! the renderer's reconstruction on the CPU (`reconstruct`).
//! Each test file uses a part of them.
#![allow(dead_code)]

mod binary;
mod paths;
mod reconstruct;
mod solving;

// Not every test file uses every part.
#[allow(unused_imports)]
pub use binary::*;
#[allow(unused_imports)]
pub use paths::*;
#[allow(unused_imports)]
pub use reconstruct::*;
#[allow(unused_imports)]
pub use solving::*;

use glam::DVec3;
use miprad::scene::{Polygon, Scene};
use miprad::vk::{Gpu, GpuDesc};

/// A device with the validation layer on; tests fail on any of its messages.
pub fn gpu() -> Gpu {
    miprad::session::open_gpu(&GpuDesc {
        validate: true,
        device_name: None,
    })
    .expect("a Vulkan device with the validation layer (run scripts/setup.sh)")
}

/// Asserts the validation layer said nothing.
pub fn assert_clean(gpu: &Gpu) {
    let m = gpu.take_messages();
    assert!(m.is_empty(), "validation messages: {m:#?}");
}

/// A quad from four corners, counter-clockwise seen from its front.
pub fn quad(c: [[f64; 3]; 4], rho: f64, e: f64, object: usize) -> Polygon {
    let c: Vec<DVec3> = c.iter().map(|p| DVec3::from_array(*p)).collect();
    Polygon::new(&c, [rho; 3], [e; 3], object)
}

/// Unit emitter at z = 1 facing down over a unit receiver at z = 0 facing up (Howell C-11).
pub fn parallel_squares(rho: f64) -> Scene {
    let emitter = quad(
        [[0., 0., 1.], [0., 1., 1.], [1., 1., 1.], [1., 0., 1.]],
        0.0,
        1.0,
        0,
    );
    let receiver = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
        rho,
        0.0,
        1,
    );
    Scene::from_polygons(
        "parallel",
        vec![emitter, receiver],
        vec!["emitter".into(), "receiver".into()],
    )
}

/// Unit emitter wall in the plane y = 0 facing +y above a unit floor in z = 0 (Howell C-14).
pub fn perpendicular_squares(rho: f64) -> Scene {
    let wall = quad(
        [[0., 0., 0.], [0., 0., 1.], [1., 0., 1.], [1., 0., 0.]],
        0.0,
        1.0,
        0,
    );
    let floor = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
        rho,
        0.0,
        1,
    );
    Scene::from_polygons(
        "perpendicular",
        vec![wall, floor],
        vec!["emitter".into(), "receiver".into()],
    )
}

/// A closed box `[0,sx] x [0,sy] x [0,sz]`, every face facing inward with reflectance `rho`
/// and emission `e`.
pub fn closed_box(s: [f64; 3], rho: f64, e: f64) -> Scene {
    let [x, y, z] = s;
    let faces = [
        [[0., 0., 0.], [x, 0., 0.], [x, y, 0.], [0., y, 0.]], // floor z=0, up
        [[0., 0., z], [0., y, z], [x, y, z], [x, 0., z]],     // ceiling, down
        [[0., 0., 0.], [0., 0., z], [x, 0., z], [x, 0., 0.]], // y=0, +y
        [[0., y, 0.], [x, y, 0.], [x, y, z], [0., y, z]],     // y=max, -y
        [[0., 0., 0.], [0., y, 0.], [0., y, z], [0., 0., z]], // x=0, +x
        [[x, 0., 0.], [x, 0., z], [x, y, z], [x, y, 0.]],     // x=max, -x
    ];
    let polys = faces
        .iter()
        .enumerate()
        .map(|(i, f)| quad(*f, rho, e, i))
        .collect();
    let names = ["floor", "ceiling", "front", "back", "left", "right"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    Scene::from_polygons("box", polys, names)
}

/// xorshift64 in [0, 1): the seeded stream the random-scene tests share.
pub fn xorshift(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `count` quads of random size, position and orientation (many crossing each other's
/// horizons, some grazing); quad 0 emits, all reflect 0.5.
pub fn random_quads(count: usize, rnd: &mut impl FnMut() -> f64) -> Scene {
    let mut polys = Vec::new();
    let mut names = Vec::new();
    for i in 0..count {
        let centre = DVec3::new(rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0, rnd() * 3.0 - 0.5);
        let a = DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5).normalize() * (0.2 + rnd());
        let n = DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5);
        let b = n.cross(a).normalize() * (0.2 + rnd());
        let c = [
            centre - a - b,
            centre + a - b,
            centre + a + b,
            centre - a + b,
        ];
        let e = if i == 0 { 1.0 } else { 0.0 };
        polys.push(quad(c.map(|p| p.to_array()), 0.5, e, i));
        names.push(format!("q{i}"));
    }
    Scene::from_polygons("random", polys, names)
}

/// `scene` with every corner multiplied by `k`.
pub fn scaled_scene(scene: &Scene, k: f64) -> Scene {
    let mut out = scene.clone();
    for p in &mut out.polygons {
        let c: Vec<DVec3> = p.corners[..p.sides as usize]
            .iter()
            .map(|c| *c * k)
            .collect();
        *p = Polygon::new(&c, p.reflectance, p.emission, p.object);
    }
    out
}

/// A unit wall (emitter, x = 0, facing +x) over a floor `l` long and 1 wide.
pub fn wall_over_long_floor(l: f64) -> Scene {
    let wall = quad(
        [[0., 0., 0.], [0., 1., 0.], [0., 1., 1.], [0., 0., 1.]],
        0.0,
        1.0,
        0,
    );
    let floor = quad(
        [[0., 0., 0.], [l, 0., 0.], [l, 1., 0.], [0., 1., 0.]],
        0.5,
        0.0,
        1,
    );
    Scene::from_polygons(
        "grazing",
        vec![wall, floor],
        vec!["emitter".into(), "receiver".into()],
    )
}

/// The unit floor z = 0 emitting upwards (rho 0) and a unit wall y = 0 facing +y (rho 0.5)
/// that runs from z = -0.3 to z = 0.7, across the floor's horizon.
pub fn wall_crossing_the_horizon() -> Scene {
    let floor = quad(
        [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
        0.0,
        1.0,
        0,
    );
    let wall = quad(
        [[0., 0., -0.3], [0., 0., 0.7], [1., 0., 0.7], [1., 0., -0.3]],
        0.5,
        0.0,
        1,
    );
    Scene::from_polygons(
        "horizon",
        vec![floor, wall],
        vec!["emitter".into(), "receiver".into()],
    )
}

/// A square of side `a` centred at `c`, in the plane z = c.z, facing +z (`up`) or -z.
pub fn square(c: [f64; 3], a: f64, up: bool, rho: f64, e: f64, object: usize) -> Polygon {
    let h = 0.5 * a;
    let [x, y, z] = c;
    let mut q = [
        [x - h, y - h, z],
        [x + h, y - h, z],
        [x + h, y + h, z],
        [x - h, y + h, z],
    ];
    if !up {
        q.swap(1, 3);
    }
    quad(q, rho, e, object)
}
