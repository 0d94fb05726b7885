//! `miprad info SCENE.obj`: what the loader found, what the cut and the hierarchy make of it
//! with the default settings, and which device a solve would use.

use super::args::{load, DeviceArgs};
use anyhow::Result;
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::radiosity::solver::SolveSettings;
use std::path::Path;

pub(crate) fn info(scene_path: &Path, args: &DeviceArgs) -> Result<()> {
    let scene = load(scene_path)?;
    let settings = SolveSettings::for_scene(&scene);
    let scene = miprad::session::mesh(&scene, &settings);
    let hierarchy = Hierarchy::new(&scene, &settings.hierarchy)?;
    println!(
        "{}: {} polygons ({} in the file, {} of them cut at aspect > {}, {} T-junctions stitched) in {} objects, {} emitters; {} nodes, {} leaves at patch size {:.4}",
        scene_path.display(),
        scene.polygons.len(),
        scene.source_polygons,
        scene.split_polygons,
        settings.hierarchy.max_aspect,
        scene.polygons.iter().map(|p| p.stitches.len()).sum::<usize>(),
        scene.objects.len(),
        scene.polygons.iter().filter(|p| p.is_emitter()).count(),
        hierarchy.node_count(),
        hierarchy.leaf_count(),
        settings.hierarchy.patch_size
    );
    if let Some(c) = &scene.camera {
        println!(
            "camera: eye {:?} target {:?} up {:?} fov {} deg",
            c.eye, c.target, c.up, c.fov_y_deg
        );
    }
    let gpu = miprad::session::open_gpu(&args.desc())?;
    println!("device: {}", gpu.name);
    Ok(())
}
