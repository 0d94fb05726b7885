//! `miprad view` under Xvfb: the window after 8 shots against `render` of the same state, the
//! real X window (captured with `xwd`) against the viewer's screenshot, and, where `xdotool`
//! is installed, a resize and an orbit drag followed by a clean exit with the validation layer
//! on; and `view --solution` of a saved solve against `render --solution` of it. Skips with a
//! note where `Xvfb` is not installed; the no-display error needs nothing.
//!
//! Tolerances. View and render run the same solve (same shots, same device, deterministic)
//! and the same `Renderer` and tone map on the same camera, so their PNGs are expected to be
//! identical; one 8-bit level is allowed for a float result that rounds across a step (as
//! would follow from any reassociation in a driver). The X window holds the bytes copied
//! into the swapchain unchanged (a byte copy into a 24-bit TrueColor visual), so the
//! capture must equal the screenshot exactly.

mod common;

use common::*;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn installed(tool: &str) -> bool {
    Command::new("which")
        .arg(tool)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// An Xvfb server this test started; killed (by its own handle) when dropped. One at a time
/// in this process: two tests choosing a display number at once could both take the same one,
/// and the one whose server lost would use the other's until it goes away.
struct Xvfb {
    child: Child,
    display: String,
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

static XVFB: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl Xvfb {
    /// Starts `Xvfb :n -screen 0 800x600x24` on the first free display number from a
    /// per-process start, and waits for its socket.
    fn start() -> Xvfb {
        // A test that failed while holding the lock poisons it; the lock itself is still good.
        let guard = XVFB.lock().unwrap_or_else(|e| e.into_inner());
        let first = 100 + std::process::id() % 400;
        for n in first..first + 50 {
            let socket = format!("/tmp/.X11-unix/X{n}");
            if Path::new(&socket).exists() || Path::new(&format!("/tmp/.X{n}-lock")).exists() {
                continue;
            }
            let mut child = Command::new("Xvfb")
                .args([
                    &format!(":{n}"),
                    "-screen",
                    "0",
                    "800x600x24",
                    "-nolisten",
                    "tcp",
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start Xvfb");
            let deadline = Instant::now() + Duration::from_secs(10);
            loop {
                if Path::new(&socket).exists() {
                    return Xvfb {
                        child,
                        display: format!(":{n}"),
                        _one_at_a_time: guard,
                    };
                }
                // Exited: the display was taken after all; try the next number.
                if child.try_wait().ok().flatten().is_some() || Instant::now() > deadline {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        panic!(
            "no free X display number for Xvfb in {first}..{}",
            first + 50
        );
    }
}

impl Drop for Xvfb {
    /// SIGTERM first, so Xvfb removes its socket and lock file; SIGKILL if it lingers.
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An 8-bit RGB image.
struct Rgb8 {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

fn read_png(path: &Path) -> Rgb8 {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(file).read_info().expect("PNG header");
    let mut data = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut data).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    data.truncate(info.buffer_size());
    Rgb8 {
        width: info.width,
        height: info.height,
        data,
    }
}

/// An `xwd` dump (X11 XWD version 7, ZPixmap, 32 bits per pixel as Xvfb's depth 24 gives).
fn read_xwd(path: &Path) -> Rgb8 {
    let d = std::fs::read(path).expect("xwd file");
    let field = |i: usize| u32::from_be_bytes([d[4 * i], d[4 * i + 1], d[4 * i + 2], d[4 * i + 3]]);
    let (header_size, version, format) = (field(0) as usize, field(1), field(2));
    assert_eq!((version, format), (7, 2), "XWD version 7, ZPixmap");
    let (width, height) = (field(4), field(5));
    let (byte_order, bits_per_pixel, bytes_per_line) = (field(7), field(11), field(12) as usize);
    let (red, green, blue) = (field(14), field(15), field(16));
    let colours = field(19) as usize;
    assert_eq!(bits_per_pixel, 32, "32-bit pixels");
    let start = header_size + 12 * colours;
    let channel = |px: u32, mask: u32| ((px & mask) >> mask.trailing_zeros()) as u8;
    let mut data = Vec::with_capacity((width * height * 3) as usize);
    for y in 0..height as usize {
        for x in 0..width as usize {
            let o = start + y * bytes_per_line + 4 * x;
            let b = [d[o], d[o + 1], d[o + 2], d[o + 3]];
            let px = if byte_order == 0 {
                u32::from_le_bytes(b)
            } else {
                u32::from_be_bytes(b)
            };
            data.extend([channel(px, red), channel(px, green), channel(px, blue)]);
        }
    }
    Rgb8 {
        width,
        height,
        data,
    }
}

/// The largest per-channel difference, and how many channels differ at all.
fn compare(a: &Rgb8, b: &Rgb8) -> (u8, usize) {
    assert_eq!((a.width, a.height), (b.width, b.height), "image sizes");
    a.data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| x.abs_diff(*y))
        .fold((0, 0), |(m, n), d| (m.max(d), n + usize::from(d > 0)))
}

#[test]
fn view_without_a_display_is_one_error_line() {
    for display in [None, Some(":4097")] {
        let (code, _, err) = Miprad::new()
            .args(["view", &cornell(), "--shots", "1"])
            .display(display)
            .output();
        assert_eq!(code, 1, "{err}");
        let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{err}");
        assert!(errors[0].contains("cannot open a window"), "{err}");
        assert!(errors[0].contains("DISPLAY"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// `view --solution` shows a saved solution without solving: its screenshot is what `render
/// --solution` writes of it (same renderer, camera and tone map; one level allowed, as above).
#[test]
fn view_of_a_saved_solution_matches_render_of_it() {
    if !installed("Xvfb") {
        println!("note: Xvfb is not installed (apt-get install xvfb); skipping the viewer check");
        return;
    }
    let x = Xvfb::start();
    let dir = temp_dir("saved");
    let solution = dir.join("cornell.mrad").to_string_lossy().into_owned();
    let scene = cornell();
    let (code, out, err) = miprad([
        "solve",
        &scene,
        "--shots",
        "8",
        "--hemicube",
        "64",
        "--save",
        &solution,
    ]);
    assert_eq!(code, 0, "solve failed:\n{out}\n{err}");
    let shot = dir.join("view.png").to_string_lossy().into_owned();
    let rendered = dir.join("render.png").to_string_lossy().into_owned();
    let size = ["--width", "128", "--height", "128", "--validate"];
    let mut args = vec![
        "view",
        &scene,
        "--solution",
        &solution,
        "--exit-after-shots",
        "0",
    ];
    args.extend(["--screenshot", &shot]);
    args.extend(size);
    let (code, out, err) = Miprad::new().args(&args).display(Some(&x.display)).output();
    assert_eq!(code, 0, "view failed:\n{out}\n{err}");
    assert!(
        out.contains("screenshot after 8 shots") && out.contains("8 shots, unshot"),
        "{out}"
    );
    // One sample a pixel, as the viewer draws (render's default is 2 x 2).
    let mut args = vec![
        "render",
        &scene,
        "--solution",
        &solution,
        "-o",
        &rendered,
        "--supersample",
        "1",
    ];
    args.extend(size);
    let (code, out, err) = miprad(&args);
    assert_eq!(code, 0, "render failed:\n{out}\n{err}");
    let (view_img, render_img) = (read_png(Path::new(&shot)), read_png(Path::new(&rendered)));
    assert_eq!((view_img.width, view_img.height), (128, 128));
    let (max, differing) = compare(&view_img, &render_img);
    assert!(
        max <= 1,
        "view and render of a solution differ by up to {max} levels ({differing} channels)"
    );
}

#[test]
fn view_screenshot_matches_render_and_the_x_window() {
    if !installed("Xvfb") {
        println!("note: Xvfb is not installed (apt-get install xvfb); skipping the viewer check");
        return;
    }
    let x = Xvfb::start();
    let dir = temp_dir("check");
    let shot = dir.join("view.png");
    let rendered = dir.join("render.png");
    let size = ["--width", "256", "--height", "256"];
    let scene = cornell();

    // 1. The viewer's screenshot after 8 shots against `render --shots 8`.
    let mut args = vec![
        "view",
        &scene,
        "--shots",
        "8",
        "--exit-after-shots",
        "8",
        "--validate",
    ];
    let shot_s = shot.to_string_lossy().into_owned();
    args.extend(["--screenshot", &shot_s]);
    args.extend(size);
    let (code, out, err) = Miprad::new().args(&args).display(Some(&x.display)).output();
    assert_eq!(code, 0, "view failed:\n{out}\n{err}");
    assert!(out.contains("screenshot after 8 shots"), "{out}");
    let rendered_s = rendered.to_string_lossy().into_owned();
    let mut args = vec![
        "render",
        &scene,
        "--shots",
        "8",
        "--validate",
        "--supersample",
        "1",
        "-o",
        &rendered_s,
    ];
    args.extend(size);
    let (code, out, err) = Miprad::new().args(&args).display(Some(&x.display)).output();
    assert_eq!(code, 0, "render failed:\n{out}\n{err}");
    let (view_img, render_img) = (read_png(&shot), read_png(&rendered));
    assert_eq!((view_img.width, view_img.height), (256, 256));
    let (max, differing) = compare(&view_img, &render_img);
    println!("view vs render after 8 shots: max difference {max} levels in {differing} channels");
    assert!(
        max <= 1,
        "view and render differ by up to {max} levels ({differing} channels)"
    );
    // Not a blank image: the lit box has bright and dark pixels.
    let (lo, hi) = view_img
        .data
        .iter()
        .fold((255, 0), |(l, h), &v| (v.min(l), v.max(h)));
    assert!(lo < 20 && hi > 200, "image range {lo}..{hi}");

    if !installed("xwd") {
        println!(
            "note: xwd is not installed (apt-get install x11-apps); skipping the window capture"
        );
        return;
    }
    // 2. The real window: the viewer stays open after the solve, `xwd` captures it.
    let live = dir.join("live.png");
    let live_s = live.to_string_lossy().into_owned();
    let mut args = vec![
        "view",
        &scene,
        "--shots",
        "8",
        "--validate",
        "--screenshot",
        &live_s,
    ];
    args.extend(size);
    let mut child = Miprad::new()
        .args(&args)
        .display(Some(&x.display))
        .command()
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start view");
    let mut stderr = child.stderr.take().expect("stderr");
    let errors = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut s);
        s
    });
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut window = None;
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut seen = Vec::new();
    loop {
        let line = match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(l) => l,
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("viewer gave no screenshot; stdout:\n{}", seen.join("\n"));
            }
        };
        if let Some(rest) = line.split("X11 window ").nth(1) {
            window = rest.split(',').next().map(str::to_string);
        }
        let done = line.starts_with("screenshot after 8 shots");
        seen.push(line);
        if done {
            break;
        }
    }
    let window = window.expect("the viewer names its X window");
    let capture = |name: &str| {
        let path = dir.join(name);
        let status = Command::new("xwd")
            .args(["-id", &window, "-silent", "-out"])
            .arg(&path)
            .env("DISPLAY", &x.display)
            .status()
            .expect("run xwd");
        assert!(status.success(), "xwd failed");
        read_xwd(&path)
    };
    let grabbed = capture("window.xwd");
    let (max, differing) = compare(&grabbed, &read_png(&live));
    println!("X window vs screenshot: max difference {max} levels in {differing} channels");
    assert_eq!(max, 0, "the X window differs from the presented image");

    if !installed("xdotool") {
        println!("note: xdotool is not installed; skipping resize and orbit (viewer killed)");
        let _ = child.kill();
        let _ = child.wait();
        return;
    }
    // 3. Resize, orbit with a drag, zoom, then Escape: a clean exit, validation included.
    let xdo = |args: &[&str]| {
        let ok = Command::new("xdotool")
            .args(args)
            .env("DISPLAY", &x.display)
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        assert!(ok, "xdotool {args:?}");
        std::thread::sleep(Duration::from_millis(500));
    };
    xdo(&["windowsize", &window, "320", "200"]);
    let resized = capture("resized.xwd");
    assert_eq!((resized.width, resized.height), (320, 200));
    xdo(&["mousemove", "--window", &window, "100", "100"]);
    xdo(&["mousedown", "1"]);
    xdo(&["mousemove", "--window", &window, "180", "130"]);
    xdo(&["mouseup", "1"]);
    let turned = capture("turned.xwd");
    let (max, differing) = compare(&resized, &turned);
    assert!(
        max > 50 && differing > 1000,
        "the drag changed little: {max} levels, {differing} channels"
    );
    // Wheel up: one line closer.
    xdo(&["click", "4"]);
    let zoomed = capture("zoomed.xwd");
    let (max, differing) = compare(&turned, &zoomed);
    assert!(
        max > 50 && differing > 1000,
        "the wheel changed little: {max} levels, {differing} channels"
    );
    // Without a window manager nothing gives the window the input focus; set it.
    xdo(&["windowfocus", "--sync", &window]);
    xdo(&["key", "Escape"]);
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for view") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the viewer did not close on Escape");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let rest: Vec<String> = rx.try_iter().collect();
    let errors = errors.join().unwrap_or_default();
    assert!(
        status.success(),
        "viewer exit {status:?}; stdout:\n{}\n{}\nstderr:\n{errors}",
        seen.join("\n"),
        rest.join("\n")
    );
}
