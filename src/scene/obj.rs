//! OBJ + MTL + camera loading with `file:line` errors. Everything that reaches [`Scene`] has
//! passed the checks below; the first bad input stops the load with one [`Error::Scene`] naming
//! the file and the line of the offending statement (`v`, `f`, `usemtl`, `mtllib`, `newmtl`,
//! `Kd`, `Ke`, a camera line), or no line where the problem is the file as a whole.
//!
//! # Why a parser of our own
//! `tobj` (4, default features) parses positions as `f32`, which is below the planarity
//! tolerance used here (1e-7 of a face's size) for ordinary scene coordinates, it panics on a
//! `Kd`/`Ke` line with fewer than three numbers, it reports out-of-range indices and undefined
//! materials without a location (or not at all), and it gives no line numbers. The subset of
//! OBJ/MTL a radiosity scene needs is small, so this module reads it line by line in `f64`.
//!
//! # What is read
//! - OBJ: `v x y z [w]` (a `w` divides; `v x y z r g b` vertex colours are ignored), `f` with
//!   `v`, `v/vt`, `v//vn` or `v/vt/vn` corners (positive 1-based or negative relative indices;
//!   texture and normal indices are ignored), `o NAME` / `g NAME...` (both start an object; a
//!   name seen before maps to the same object; faces before any `o`/`g` go to `default`),
//!   `usemtl`, `mtllib` (one or more files, relative to the OBJ). `vt vn vp s l p mg` and the
//!   free-form statements are recognised and ignored. A file whose first statement is not an OBJ
//!   keyword is "not an OBJ file"; a later unknown keyword is a warning.
//! - MTL: `newmtl`, `Kd` (reflectance, 1 or 3 numbers, each in [0, 1)), `Ke` (emitted
//!   radiosity in W/m^2 per channel, 1 or 3 numbers, each finite and >= 0; absent means 0).
//!   Every material must have a `Kd`. Other statements are ignored.
//! - Camera: `STEM.camera` beside the OBJ, optional; lines `eye X Y Z`, `target X Y Z`,
//!   `up X Y Z`, `fov_deg F` (vertical, in (0, 180)), each exactly once; `#` comments.
//!
//! # Choices
//! - A face with no `usemtl` before it is an error (no default material: a silent grey would
//!   hide a broken material file).
//! - A scene without faces, or without a face whose material emits, is an error.
//! - Faces are one-sided; the front is the side from which the corners run counter-clockwise.
//!   The loader never flips a face.
//!
//! # Face checks and repairs, in this order (L = longest edge, D = largest corner distance)
//! 1. A vertex used twice, or two corners closer than `1e-9 L`: degenerate, error.
//! 2. Area (Newell) below `1e-12 L^2`: zero-area, error.
//! 3. Planarity: `dev` = the largest distance of a corner from the best-fit plane (through the
//!    centroid, with the Newell normal), divided by `D`. `dev > 5e-3`: error. `1e-7 < dev <=
//!    5e-3`: the corners are projected onto that plane and a warning is recorded. The limit is
//!    5e-3 and not tighter because the measured Cornell box's left (red) wall is off plane by
//!    `dev = 1.0e-3` (its fourth corner is 3.2 mm off the plane of the other three, over a
//!    784 mm diagonal).
//! 4. Corners whose turning angle is below 1e-9 rad (on a straight edge) are dropped, with a
//!    warning; a quad that loses one becomes a triangle.
//! 5. Convexity from the turning angles about the normal: they must sum to 2 pi (else the face
//!    is self-intersecting, error). A convex triangle or quad is kept as it is. A quad with one
//!    reflex corner is split into two triangles along the diagonal through that corner, with a
//!    warning. A convex n-gon (n > 4) is split as a fan from its first corner into quads
//!    `(0, 1, 2, 3), (0, 3, 4, 5), ...` and, for odd n, one final triangle, all with the face's
//!    material and object and no warning. A non-convex n-gon is an error.

use super::{newell_normal, Camera, Polygon, Rgb, Scene, Warning, WarningKind};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Two corners closer than this times the longest edge coincide.
const COINCIDENT_REL: f64 = 1e-9;
/// A face whose area is below this times its longest edge squared has zero area.
const ZERO_AREA_REL: f64 = 1e-12;
/// Off-plane distance (relative to the face's size) above which a face is repaired.
const PLANAR_REPAIR_REL: f64 = 1e-7;
/// Off-plane distance (relative to the face's size) above which a face is rejected.
const PLANAR_ERROR_REL: f64 = 5e-3;
/// Turning angles (radians) at most this small mark a corner on a straight edge.
const STRAIGHT_RAD: f64 = 1e-9;

/// OBJ keywords this loader ignores (texture/normal data, smoothing, points, lines, free-form).
#[rustfmt::skip]
const IGNORED_OBJ: &[&str] = &[
    "vt", "vn", "vp", "s", "l", "p", "mg", "cstype", "deg", "bmat", "step", "curv", "curv2",
    "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "lod", "usemap", "maplib",
    "shadow_obj", "trace_obj", "ctech", "stech", "bevel", "c_interp", "d_interp", "call", "csh",
];

/// Overlap warnings listed one by one before the rest are counted.
const MAX_OVERLAP_WARNINGS: usize = 10;

/// One warning per pair of faces among `pairs` (polygon indices; an n-gon's pieces count as
/// their face, each pair of lines once), `one(first line, second line)`, at most
/// [`MAX_OVERLAP_WARNINGS`] of them and then `more(count)` for the rest.
fn pair_warnings(
    pairs: &[(usize, usize)],
    polygon_lines: &[usize],
    kind: WarningKind,
    one: impl Fn(usize, usize) -> String,
    more: impl Fn(usize) -> String,
) -> Vec<Warning> {
    let mut lines: Vec<(usize, usize)> = pairs
        .iter()
        .map(|&(i, j)| (polygon_lines[i], polygon_lines[j]))
        .filter(|(a, b)| a != b)
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    lines.sort_unstable();
    lines.dedup();
    let mut out: Vec<Warning> = lines
        .iter()
        .take(MAX_OVERLAP_WARNINGS)
        .map(|&(first, second)| Warning::new(kind, one(first, second)))
        .collect();
    if lines.len() > MAX_OVERLAP_WARNINGS {
        out.push(Warning::new(kind, more(lines.len() - MAX_OVERLAP_WARNINGS)));
    }
    out
}

pub(super) fn load(path: &Path) -> Result<Scene> {
    let text = read_text(path)?;
    let obj = parse_obj(path, &text)?;
    let mut warnings = obj.warnings;

    // Materials by name; a usemtl of an undefined name is an error at its line.
    let by_name: HashMap<&str, usize> = obj
        .materials
        .iter()
        .enumerate()
        .map(|(i, m)| (m.name.as_str(), i))
        .collect();
    let mut use_material = Vec::with_capacity(obj.usemtl.len());
    for u in &obj.usemtl {
        match by_name.get(u.name.as_str()) {
            Some(&m) => use_material.push(m),
            None => {
                let libs = if obj.libraries.is_empty() {
                    "no mtllib was given".to_string()
                } else {
                    let names: Vec<String> = obj
                        .libraries
                        .iter()
                        .map(|l| l.display().to_string())
                        .collect();
                    format!("not defined in {}", names.join(", "))
                };
                return Err(Error::scene(
                    path,
                    Some(u.line),
                    format!("usemtl '{}': no such material ({libs})", u.name),
                ));
            }
        }
    }

    if obj.faces.is_empty() {
        return Err(Error::scene(
            path,
            None,
            "the scene has no faces (no `f` statement)",
        ));
    }

    let mut objects: Vec<String> = Vec::new();
    let mut object_index: HashMap<usize, usize> = HashMap::new();
    let mut polygons = Vec::with_capacity(obj.faces.len());
    let mut polygon_lines = Vec::with_capacity(obj.faces.len());
    for face in &obj.faces {
        let at = |msg: String| Error::scene(path, Some(face.line), msg);
        let Some(u) = face.usemtl else {
            return Err(at("face has no material: no `usemtl` precedes it".into()));
        };
        let material = &obj.materials[use_material[u]];
        let mut corners = Vec::with_capacity(face.vertices.len());
        for &(token, index) in &face.vertices {
            let Some(&p) = index.and_then(|i| obj.vertices.get(i)) else {
                return Err(at(format!(
                    "vertex index {token} out of range: the file defines {} vertices",
                    obj.vertices.len()
                )));
            };
            corners.push(p);
        }
        let ids: Vec<usize> = face.vertices.iter().map(|v| v.1.unwrap_or(0)).collect();
        let built = build_face(&ids, &corners).map_err(at)?;
        for w in built.warnings {
            warnings.push(Warning::new(
                w.kind,
                format!("{}:{}: {}", path.display(), face.line, w.message),
            ));
        }
        let object = *object_index.entry(face.object).or_insert_with(|| {
            objects.push(obj.object_names[face.object].clone());
            objects.len() - 1
        });
        for piece in built.pieces {
            polygons.push(Polygon::new(&piece, material.kd, material.ke, object));
            polygon_lines.push(face.line);
        }
    }

    // Coplanar overlaps are legal but ambiguous: warn, naming both faces' lines.
    let overlaps = super::coplanar_overlaps(&polygons);
    warnings.extend(pair_warnings(
        &overlaps,
        &polygon_lines,
        WarningKind::CoplanarOverlap,
        |first, second| format!(
            "{}:{second}: face overlaps the coplanar, same-facing face at line {first}; which one the hemicube sees is the rasteriser's (deterministic) choice",
            path.display(),
        ),
        |more| format!("{}: {more} more pairs of coplanar overlapping faces", path.display()),
    ));

    // Back-to-back faces (a two-sided sheet written as two faces) would tie in the hemicube's
    // depth test, each one's back face as near as the other's front: moved apart, after the
    // overlaps above are found in the faces as written.
    let sheets = super::separate_back_to_back(&mut polygons);
    warnings.extend(pair_warnings(
        &sheets,
        &polygon_lines,
        WarningKind::BackToBack,
        |first, second| format!(
            "{}:{second}: face lies back to back with the face at line {first} (a two-sided sheet); each moved {:.0e} of the scene's size along its normal so that the hemicube tells them apart",
            path.display(),
            super::BACK_TO_BACK_OFFSET,
        ),
        |more| format!("{}: {more} more pairs of back-to-back faces, moved apart", path.display()),
    ));

    if !polygons.iter().any(Polygon::is_emitter) {
        return Err(Error::scene(
            path,
            None,
            "the scene has no emitter: no face uses a material with Ke > 0",
        ));
    }

    let camera_path = path.with_extension("camera");
    let camera = if camera_path.is_file() {
        Some(parse_camera(&camera_path, &read_text(&camera_path)?)?)
    } else {
        None
    };

    Ok(Scene {
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        source_polygons: polygons.len(),
        split_polygons: 0,
        polygons,
        objects,
        camera,
        warnings,
        cuts: Vec::new(),
    })
}

// ---------------------------------------------------------------------------------------------
// Text

/// The file as text: unreadable is an `Io` error; binary (a NUL byte) or non-UTF-8 content is
/// a scene error at the line where it starts.
fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let line_of = |offset: usize| 1 + bytes[..offset].iter().filter(|&&b| b == b'\n').count();
    if let Some(nul) = bytes.iter().position(|&b| b == 0) {
        return Err(Error::scene(
            path,
            Some(line_of(nul)),
            "not a text file (binary data: a NUL byte)",
        ));
    }
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        Error::scene(
            path,
            Some(line_of(e.valid_up_to())),
            "not a text file (invalid UTF-8)",
        )
    })?;
    Ok(text.strip_prefix('\u{feff}').unwrap_or(text).to_owned())
}

/// `(line number, keyword, rest)` of every statement, comments and blank lines skipped.
fn statements(text: &str) -> impl Iterator<Item = (usize, &str, &str)> {
    text.lines().enumerate().filter_map(|(i, raw)| {
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            return None;
        }
        let (keyword, rest) = content
            .split_once(char::is_whitespace)
            .unwrap_or((content, ""));
        Some((i + 1, keyword, rest.trim()))
    })
}

/// Finite numbers, as many as one of `counts`.
fn numbers(keyword: &str, rest: &str, counts: &[usize]) -> std::result::Result<Vec<f64>, String> {
    let tokens: Vec<&str> = rest.split_whitespace().collect();
    if !counts.contains(&tokens.len()) {
        let want: Vec<String> = counts.iter().map(usize::to_string).collect();
        return Err(format!(
            "`{keyword}` needs {} numbers, found {}",
            want.join(" or "),
            tokens.len()
        ));
    }
    tokens
        .iter()
        .map(|t| match t.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            Ok(_) => Err(format!("`{keyword}`: value '{t}' is not finite")),
            Err(_) => Err(format!("`{keyword}`: '{t}' is not a number")),
        })
        .collect()
}

/// An RGB triple from 1 (grey) or 3 numbers.
fn rgb(keyword: &str, rest: &str) -> std::result::Result<Rgb, String> {
    if let Some(first) = rest.split_whitespace().next() {
        if first == "spectral" || first == "xyz" {
            return Err(format!(
                "`{keyword} {first}` is not supported; give RGB values"
            ));
        }
    }
    let v = numbers(keyword, rest, &[1, 3])?;
    Ok(if v.len() == 1 {
        [v[0]; 3]
    } else {
        [v[0], v[1], v[2]]
    })
}

// ---------------------------------------------------------------------------------------------
// OBJ and MTL

struct Material {
    name: String,
    kd: Rgb,
    ke: Rgb,
    file: PathBuf,
    line: usize,
}

struct UseMtl {
    name: String,
    line: usize,
}

struct Face {
    line: usize,
    /// `(index as written, resolved 0-based index or None when out of range)`.
    vertices: Vec<(i64, Option<usize>)>,
    /// Index into `ParsedObj::usemtl` of the last `usemtl` before the face.
    usemtl: Option<usize>,
    /// Index into `ParsedObj::object_names`.
    object: usize,
}

struct ParsedObj {
    vertices: Vec<DVec3>,
    faces: Vec<Face>,
    usemtl: Vec<UseMtl>,
    materials: Vec<Material>,
    libraries: Vec<PathBuf>,
    object_names: Vec<String>,
    warnings: Vec<Warning>,
}

fn parse_obj(path: &Path, text: &str) -> Result<ParsedObj> {
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut out = ParsedObj {
        vertices: Vec::new(),
        faces: Vec::new(),
        usemtl: Vec::new(),
        materials: Vec::new(),
        libraries: Vec::new(),
        object_names: vec!["default".to_string()],
        warnings: Vec::new(),
    };
    let mut object_by_name: HashMap<String, usize> = HashMap::from([("default".to_string(), 0)]);
    let mut object = 0;
    let mut usemtl = None;
    let mut recognised = false;
    let mut unknown_warned: Vec<String> = Vec::new();
    // Positive indices may point forward; they are checked once all vertices are known.
    let mut forward: Vec<(usize, usize)> = Vec::new();

    for (line, keyword, rest) in statements(text) {
        let at = |msg: String| Error::scene(path, Some(line), msg);
        match keyword {
            "v" => {
                let v = numbers("v", rest, &[3, 4, 6]).map_err(at)?;
                let mut p = DVec3::new(v[0], v[1], v[2]);
                if v.len() == 4 {
                    if v[3] == 0.0 {
                        return Err(at("`v`: weight w = 0".into()));
                    }
                    p /= v[3];
                    if !p.is_finite() {
                        return Err(at(
                            "`v`: coordinate is not finite after dividing by w".into()
                        ));
                    }
                }
                out.vertices.push(p);
            }
            "f" => {
                let tokens: Vec<&str> = rest.split_whitespace().collect();
                if tokens.len() < 3 {
                    return Err(at(format!(
                        "face has {} corners, needs at least 3",
                        tokens.len()
                    )));
                }
                let mut vertices = Vec::with_capacity(tokens.len());
                for t in tokens {
                    let first = t.split('/').next().unwrap_or("");
                    let index: i64 = first.parse().map_err(|_| {
                        at(format!(
                            "face corner '{t}': '{first}' is not a vertex index"
                        ))
                    })?;
                    let defined = out.vertices.len();
                    let resolved = match index {
                        0 => return Err(at("vertex index 0: OBJ indices start at 1".into())),
                        i if i < 0 => {
                            let back = i.unsigned_abs() as usize;
                            if back > defined {
                                return Err(at(format!(
                                    "relative vertex index {i} out of range: {defined} vertices \
                                     are defined before this line"
                                )));
                            }
                            Some(defined - back)
                        }
                        i => {
                            let i = (i - 1) as usize;
                            if i >= defined {
                                forward.push((out.faces.len(), vertices.len()));
                            }
                            Some(i)
                        }
                    };
                    vertices.push((index, resolved));
                }
                out.faces.push(Face {
                    line,
                    vertices,
                    usemtl,
                    object,
                });
            }
            "o" | "g" => {
                let name = rest.split_whitespace().collect::<Vec<_>>().join(" ");
                let name = if name.is_empty() {
                    "default".to_string()
                } else {
                    name
                };
                object = *object_by_name.entry(name.clone()).or_insert_with(|| {
                    out.object_names.push(name);
                    out.object_names.len() - 1
                });
            }
            "usemtl" => {
                if rest.is_empty() {
                    return Err(at("`usemtl` without a material name".into()));
                }
                out.usemtl.push(UseMtl {
                    name: rest.to_string(),
                    line,
                });
                usemtl = Some(out.usemtl.len() - 1);
            }
            "mtllib" => {
                if rest.is_empty() {
                    return Err(at("`mtllib` without a file name".into()));
                }
                for name in rest.split_whitespace() {
                    let lib = dir.join(name);
                    if out.libraries.contains(&lib) {
                        continue;
                    }
                    let text = match read_text(&lib) {
                        Ok(text) => text,
                        Err(Error::Io { source, .. }) => {
                            return Err(at(format!(
                                "cannot read material library '{name}' ({}): {source}",
                                lib.display()
                            )))
                        }
                        Err(e) => return Err(e),
                    };
                    parse_mtl(&lib, &text, &mut out.materials)?;
                    out.libraries.push(lib);
                }
            }
            k if IGNORED_OBJ.contains(&k) => {}
            k => {
                if !recognised {
                    return Err(at(format!(
                        "not an OBJ file: '{}' is not an OBJ statement",
                        k.chars().take(40).collect::<String>()
                    )));
                }
                if !unknown_warned.iter().any(|w| w == k) {
                    out.warnings.push(Warning::new(
                        WarningKind::UnknownStatement,
                        format!("{}:{line}: unknown statement '{k}' ignored", path.display()),
                    ));
                    unknown_warned.push(k.to_string());
                }
                continue;
            }
        }
        recognised = true;
    }

    for (f, c) in forward {
        let face = &mut out.faces[f];
        if face.vertices[c].1.is_some_and(|i| i >= out.vertices.len()) {
            face.vertices[c].1 = None;
        }
    }
    Ok(out)
}

fn parse_mtl(path: &Path, text: &str, materials: &mut Vec<Material>) -> Result<()> {
    struct Pending {
        name: String,
        line: usize,
        kd: Option<Rgb>,
        ke: Rgb,
    }
    fn finish(path: &Path, p: Pending, materials: &mut Vec<Material>) -> Result<()> {
        let Some(kd) = p.kd else {
            return Err(Error::scene(
                path,
                Some(p.line),
                format!("material '{}' has no `Kd` (reflectance)", p.name),
            ));
        };
        materials.push(Material {
            name: p.name,
            kd,
            ke: p.ke,
            file: path.to_path_buf(),
            line: p.line,
        });
        Ok(())
    }

    let mut current: Option<Pending> = None;
    for (line, keyword, rest) in statements(text) {
        let at = |msg: String| Error::scene(path, Some(line), msg);
        match keyword {
            "newmtl" => {
                if rest.is_empty() {
                    return Err(at("`newmtl` without a material name".into()));
                }
                if let Some(p) = current.take() {
                    finish(path, p, materials)?;
                }
                if let Some(m) = materials.iter().find(|m| m.name == rest) {
                    return Err(at(format!(
                        "material '{rest}' is already defined at {}:{}",
                        m.file.display(),
                        m.line
                    )));
                }
                current = Some(Pending {
                    name: rest.to_string(),
                    line,
                    kd: None,
                    ke: [0.0; 3],
                });
            }
            "Kd" | "Ke" => {
                let Some(p) = current.as_mut() else {
                    return Err(at(format!("`{keyword}` before any `newmtl`")));
                };
                let v = rgb(keyword, rest).map_err(at)?;
                if keyword == "Kd" {
                    if let Some(x) = v.iter().find(|x| !(0.0..1.0).contains(*x)) {
                        return Err(at(format!(
                            "reflectance Kd {x} of material '{}' is outside [0, 1)",
                            p.name
                        )));
                    }
                    p.kd = Some(v);
                } else {
                    if let Some(x) = v.iter().find(|x| **x < 0.0) {
                        return Err(at(format!(
                            "emission Ke {x} of material '{}' is negative",
                            p.name
                        )));
                    }
                    p.ke = v;
                }
            }
            _ => {}
        }
    }
    if let Some(p) = current.take() {
        finish(path, p, materials)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Faces

/// A validated face: one or more convex planar pieces of 3 or 4 corners, plus repair notes.
#[derive(Debug)]
struct Built {
    pieces: Vec<Vec<DVec3>>,
    warnings: Vec<Warning>,
}

/// Checks and, where documented, repairs one face. `ids` are the vertex indices (for
/// messages and repeated-vertex checks), `pts` their positions.
fn build_face(ids: &[usize], pts: &[DVec3]) -> std::result::Result<Built, String> {
    let n = pts.len();
    let mut warnings = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if ids[i] == ids[j] {
                return Err(format!(
                    "degenerate face: vertex {} is used twice",
                    ids[i] + 1
                ));
            }
        }
    }
    let longest = (0..n)
        .map(|i| (pts[(i + 1) % n] - pts[i]).length())
        .fold(0.0, f64::max);
    for i in 0..n {
        for j in i + 1..n {
            if (pts[i] - pts[j]).length() <= COINCIDENT_REL * longest {
                return Err(format!(
                    "degenerate face: corners {} and {} (vertices {} and {}) coincide",
                    i + 1,
                    j + 1,
                    ids[i] + 1,
                    ids[j] + 1
                ));
            }
        }
    }
    let newell = newell_normal(pts);
    let area = 0.5 * newell.length();
    if !(longest.is_finite() && area.is_finite()) {
        return Err("face too large: its size overflows f64".into());
    }
    // `area <= 0` as well: for coordinates near 1e-160 both sides underflow to 0.
    let normal_ok = (newell / newell.length()).is_finite();
    if area <= 0.0 || area < ZERO_AREA_REL * longest * longest || !normal_ok {
        return Err(format!(
            "zero-area face: area {area:.3e} for a longest edge of {longest:.3e}"
        ));
    }
    let normal = newell / newell.length();

    let mut pts = pts.to_vec();
    if n > 3 {
        let centroid = pts.iter().copied().sum::<DVec3>() / n as f64;
        let diameter = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| (pts[i] - pts[j]).length())
            .fold(0.0, f64::max);
        let off = pts
            .iter()
            .map(|p| (*p - centroid).dot(normal).abs())
            .fold(0.0, f64::max);
        let dev = off / diameter;
        if dev > PLANAR_ERROR_REL {
            return Err(format!(
                "non-planar face: a corner is {off:.3e} off the face's plane, {dev:.2e} of its \
                 size (limit {PLANAR_ERROR_REL:e})"
            ));
        }
        if dev > PLANAR_REPAIR_REL {
            for p in &mut pts {
                *p -= (*p - centroid).dot(normal) * normal;
            }
            warnings.push(Warning::new(
                WarningKind::NonPlanarFace,
                format!(
                    "slightly non-planar face (a corner {off:.3e} off its plane, {dev:.2e} of its \
                 size): corners projected onto the best-fit plane"
                ),
            ));
        }
    }

    // Turning angle at each corner about the normal; positive for a counter-clockwise turn.
    let turning = |pts: &[DVec3]| -> Vec<f64> {
        let m = pts.len();
        (0..m)
            .map(|i| {
                let e_in = pts[i] - pts[(i + m - 1) % m];
                let e_out = pts[(i + 1) % m] - pts[i];
                e_in.cross(e_out).dot(normal).atan2(e_in.dot(e_out))
            })
            .collect()
    };
    let mut angles = turning(&pts);
    if angles
        .iter()
        .any(|a| a.abs() > std::f64::consts::PI - STRAIGHT_RAD)
    {
        return Err("degenerate face: an edge doubles back on itself".into());
    }
    let straight: Vec<usize> = (0..pts.len())
        .filter(|&i| angles[i].abs() <= STRAIGHT_RAD)
        .collect();
    if !straight.is_empty() {
        let names: Vec<String> = straight.iter().map(|i| (i + 1).to_string()).collect();
        warnings.push(Warning::new(
            WarningKind::StraightCorner,
            format!(
                "corner(s) {} lie on a straight edge and were dropped",
                names.join(", ")
            ),
        ));
        pts = pts
            .into_iter()
            .enumerate()
            .filter(|(i, _)| !straight.contains(i))
            .map(|(_, p)| p)
            .collect();
        angles = turning(&pts);
    }
    let m = pts.len();
    let total: f64 = angles.iter().sum();
    if (total - std::f64::consts::TAU).abs() > 1e-6 {
        return Err(format!(
            "self-intersecting face: its corners turn by {:.1} degrees in all, not 360",
            total.to_degrees()
        ));
    }
    let reflex: Vec<usize> = (0..m).filter(|&i| angles[i] < 0.0).collect();
    let pieces = match (m, reflex.as_slice()) {
        (3 | 4, []) => vec![pts],
        (4, &[r]) => {
            warnings.push(Warning::new(
                WarningKind::NonConvexQuad,
                format!(
                    "non-convex quad (corner {} is reflex): split into two triangles along the \
                 diagonal through it",
                    r + 1
                ),
            ));
            let c = |k: usize| pts[(r + k) % 4];
            vec![vec![c(0), c(1), c(2)], vec![c(2), c(3), c(0)]]
        }
        (_, []) => {
            let mut pieces = Vec::new();
            let mut k = 1;
            while k + 2 < m {
                pieces.push(vec![pts[0], pts[k], pts[k + 1], pts[k + 2]]);
                k += 2;
            }
            if k + 1 < m {
                pieces.push(vec![pts[0], pts[k], pts[k + 1]]);
            }
            pieces
        }
        (_, r) => {
            return Err(format!(
                "non-convex face with {m} corners (corner {} is reflex): split it into convex \
                 pieces",
                r[0] + 1
            ))
        }
    };
    Ok(Built { pieces, warnings })
}

// ---------------------------------------------------------------------------------------------
// Camera

fn parse_camera(path: &Path, text: &str) -> Result<Camera> {
    let mut eye = None;
    let mut target = None;
    let mut up = None;
    let mut fov = None;
    for (line, keyword, rest) in statements(text) {
        let at = |msg: String| Error::scene(path, Some(line), msg);
        let slot = match keyword {
            "eye" => &mut eye,
            "target" => &mut target,
            "up" => &mut up,
            "fov_deg" => &mut fov,
            k => {
                return Err(at(format!(
                    "unknown camera statement '{k}' (expected eye, target, up, fov_deg)"
                )))
            }
        };
        if slot.is_some() {
            return Err(at(format!("`{keyword}` given twice")));
        }
        let count = if keyword == "fov_deg" { 1 } else { 3 };
        let v = numbers(keyword, rest, &[count]).map_err(at)?;
        *slot = Some((v, line));
    }
    let missing = |k: &str| Error::scene(path, None, format!("camera: missing `{k}`"));
    let vec3 = |v: &[f64]| DVec3::new(v[0], v[1], v[2]);
    let (eye, _) = eye.ok_or_else(|| missing("eye"))?;
    let (target, target_line) = target.ok_or_else(|| missing("target"))?;
    let (up, up_line) = up.ok_or_else(|| missing("up"))?;
    let (fov, fov_line) = fov.ok_or_else(|| missing("fov_deg"))?;
    let (eye, target, up, fov) = (vec3(&eye), vec3(&target), vec3(&up), fov[0]);
    let view = target - eye;
    if view.length() == 0.0 {
        return Err(Error::scene(
            path,
            Some(target_line),
            "camera: target equals eye",
        ));
    }
    if up.length() == 0.0 || view.normalize().cross(up.normalize()).length() < 1e-6 {
        return Err(Error::scene(
            path,
            Some(up_line),
            "camera: `up` is zero or parallel to the view direction",
        ));
    }
    if fov <= 0.0 || fov >= 180.0 {
        return Err(Error::scene(
            path,
            Some(fov_line),
            format!("camera: fov_deg {fov} is outside (0, 180)"),
        ));
    }
    Ok(Camera {
        eye,
        target,
        up,
        fov_y_deg: fov,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    fn ids(n: usize) -> Vec<usize> {
        (0..n).collect()
    }

    #[test]
    fn convex_quad_kept() {
        let q = [v(0., 0., 0.), v(1., 0., 0.), v(1., 1., 0.), v(0., 1., 0.)];
        let b = build_face(&ids(4), &q).unwrap();
        assert_eq!(b.pieces, vec![q.to_vec()]);
        assert!(b.warnings.is_empty());
    }

    #[test]
    fn reflex_quad_split_through_reflex_corner() {
        // Corner 3 (index 2) is pushed inwards: a dart.
        let q = [v(0., 0., 0.), v(2., 0., 0.), v(0.5, 0.5, 0.), v(0., 2., 0.)];
        let b = build_face(&ids(4), &q).unwrap();
        assert_eq!(b.pieces.len(), 2);
        assert_eq!(b.pieces[0][0], q[2]);
        assert_eq!(b.pieces[1][0], q[0]);
        let area: f64 = b.pieces.iter().map(|p| 0.5 * newell_normal(p).z).sum();
        assert!((area - 0.5 * newell_normal(&q).z).abs() < 1e-12, "{area}");
        assert!(b.warnings[0].message.contains("non-convex quad"));
    }

    #[test]
    fn hexagon_fans_into_two_quads_and_heptagon_adds_a_triangle() {
        for n in [5usize, 6, 7, 8] {
            let pts: Vec<DVec3> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    v(a.cos(), a.sin(), 0.0)
                })
                .collect();
            let b = build_face(&ids(n), &pts).unwrap();
            assert_eq!(b.pieces.len(), (n - 2) / 2 + (n - 2) % 2, "n = {n}");
            let area: f64 = b.pieces.iter().map(|p| 0.5 * newell_normal(p).z).sum();
            assert!((area - 0.5 * newell_normal(&pts).z).abs() < 1e-12);
            assert!(b.pieces.iter().all(|p| p.len() == 3 || p.len() == 4));
        }
    }

    #[test]
    fn straight_corner_dropped() {
        let q = [v(0., 0., 0.), v(1., 0., 0.), v(2., 0., 0.), v(0., 1., 0.)];
        let b = build_face(&ids(4), &q).unwrap();
        assert_eq!(b.pieces, vec![vec![q[0], q[2], q[3]]]);
        assert!(b.warnings[0].message.contains("straight edge"));
    }

    #[test]
    fn slight_non_planarity_repaired_large_rejected() {
        let q = |h: f64| [v(0., 0., 0.), v(1., 0., 0.), v(1., 1., h), v(0., 1., 0.)];
        let b = build_face(&ids(4), &q(1e-5)).unwrap();
        let p = &b.pieces[0];
        let n = newell_normal(p).normalize();
        for c in p {
            assert!((*c - p[0]).dot(n).abs() < 1e-15);
        }
        assert!(b.warnings[0].message.contains("non-planar"));
        assert!(build_face(&ids(4), &q(1e-9)).unwrap().warnings.is_empty());
        assert!(build_face(&ids(4), &q(0.1))
            .unwrap_err()
            .contains("non-planar"));
    }

    #[test]
    fn degenerate_faces_rejected() {
        let collinear = [v(0., 0., 0.), v(1., 0., 0.), v(2., 0., 0.)];
        assert!(build_face(&ids(3), &collinear)
            .unwrap_err()
            .contains("zero-area"));
        let repeated = [v(0., 0., 0.), v(1., 0., 0.), v(0., 0., 0.)];
        assert!(build_face(&[0, 1, 0], &repeated)
            .unwrap_err()
            .contains("used twice"));
        assert!(build_face(&ids(3), &repeated)
            .unwrap_err()
            .contains("coincide"));
        let bowtie = [v(0., 0., 0.), v(1., 1., 0.), v(1., 0., 0.), v(0., 1., 0.)];
        assert!(build_face(&ids(4), &bowtie).is_err());
        let skew_bowtie = [v(0., 0., 0.), v(2., 1., 0.), v(2., 0., 0.), v(0., 2., 0.)];
        assert!(build_face(&ids(4), &skew_bowtie)
            .unwrap_err()
            .contains("self-intersecting"));
        let l_shape = [
            v(0., 0., 0.),
            v(2., 0., 0.),
            v(2., 1., 0.),
            v(1., 1., 0.),
            v(1., 2., 0.),
            v(0., 2., 0.),
        ];
        assert!(build_face(&ids(6), &l_shape)
            .unwrap_err()
            .contains("non-convex"));
    }

    #[test]
    fn statements_skip_comments_and_keep_lines() {
        let s: Vec<_> = statements("# c\n\nv 1 2 3 # x\n  f 1 2 3\r\n").collect();
        assert_eq!(s, vec![(3, "v", "1 2 3"), (4, "f", "1 2 3")]);
    }
}
