//! `miprad view`: the solution in a window, updated after every shot, with an orbit camera;
//! or a saved solution (`--solution`), shown without solving.

use super::args::{ImageArgs, SolveArgs};
use super::solve::{load_solution, SolutionArgs, NOT_WITH_SOLUTION, SHAPING};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use glam::{DQuat, DVec3};
use miprad::radiosity::hierarchy::Hierarchy;
use miprad::render::{check_output_path, tone_map, write_image, RenderSettings, Renderer};
use miprad::scene::{Camera, Scene};
use miprad::session::Session;
use miprad::vk::context::GpuShared;
use miprad::vk::window::{Presented, Presenter};
use std::path::PathBuf;
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::raw_window_handle::{HasDisplayHandle, HasWindowHandle, RawWindowHandle};
use winit::window::{Window, WindowId};

#[derive(Args, Clone)]
pub(crate) struct ViewArgs {
    /// The scene (.obj).
    pub scene: PathBuf,
    #[command(flatten)]
    pub solve: SolveArgs,
    #[command(flatten)]
    pub saved: SolutionArgs,
    #[command(flatten)]
    pub image: ImageArgs,
    /// Show this saved solution (from `solve --save`) instead of solving; the options that
    /// shape or stop a solve do not apply.
    #[arg(long, value_name = "SOLUTION.mrad", conflicts_with_all = SHAPING,
          conflicts_with_all = NOT_WITH_SOLUTION)]
    pub solution: Option<PathBuf>,
    /// Exit once the image after N shots is on screen (or the solve stopped before N shots),
    /// after writing --screenshot. For tests and scripts.
    #[arg(long)]
    pub exit_after_shots: Option<usize>,
    /// Write the image on screen as PNG (the same bytes and tone map as `render`): when
    /// --exit-after-shots is reached, else when the solve stops.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
}

/// `miprad view`: solves shot by shot in a window. After each shot the hierarchy is pushed
/// (which changes no result: the shooter choice counts pending dI), rendered by the same
/// [`Renderer`] as `render`, tone-mapped on the CPU with `render`'s PNG tone map and copied
/// into the swapchain ([`miprad::vk::window::Presenter`]). So the window after N shots shows
/// the bytes `render --shots N` writes. The solve stops at its stop condition; the window stays
/// open (orbit with the left mouse button, zoom with the wheel, Escape or Q closes) unless
/// `--exit-after-shots` ends it. With `--solution` the saved solution is shown as it is, as
/// `render --solution` draws it.
pub(crate) fn view(args: &ViewArgs) -> Result<()> {
    if let Some(p) = &args.screenshot {
        check_output_path(p)?;
        if miprad::render::format_of(p)? != miprad::render::Format::Png {
            bail!(
                "invalid setting --screenshot: {} must be a .png",
                p.display()
            );
        }
    }
    args.solve.check_outputs()?;
    if !args.image.exposure.is_finite() {
        bail!(
            "invalid setting --exposure: {} must be finite",
            args.image.exposure
        );
    }
    if args.image.width == 0 || args.image.height == 0 {
        bail!(
            "invalid setting --width: window {}x{} must be at least 1x1",
            args.image.width,
            args.image.height
        );
    }
    // A saved solution, or the scene to solve (resumed or not).
    let loaded = match &args.solution {
        Some(path) => Loaded::Saved(load_solution(path, &args.scene)?),
        None => Loaded::Solve(args.saved.prepare(&args.solve, &args.scene)?),
    };

    // The display comes first: the Vulkan instance needs its surface extensions.
    let hint = "start an X server (for example `Xvfb :99 &`) and set DISPLAY=:99";
    let display_name = std::env::var("DISPLAY").unwrap_or_default();
    if display_name.is_empty() {
        bail!("cannot open a window: DISPLAY is not set; {hint}");
    }
    let event_loop = EventLoop::new().map_err(|e| {
        // winit says "os error at FILE:LINE: MESSAGE"; the user needs only the message.
        let msg = e.to_string();
        let msg = msg
            .strip_prefix("os error at ")
            .and_then(|rest| rest.split_once(": ").map(|(_, m)| m.to_string()))
            .unwrap_or(msg);
        anyhow!("cannot open a window on DISPLAY={display_name}: {msg}; {hint}")
    })?;
    let display = event_loop
        .display_handle()
        .map_err(|e| anyhow!("cannot open a window: {e}"))?
        .as_raw();
    let extensions = miprad::vk::window::required_extensions(display)?;
    let gpu = GpuShared::with_extensions(&args.solve.device.desc(), &extensions)?;

    let (scene, source) = match &loaded {
        Loaded::Saved(saved) => (
            &saved.0,
            Source::Saved {
                hierarchy: &saved.1,
                shots: saved.2.shots(),
                unshot: saved.2.unshot_fraction,
            },
        ),
        Loaded::Solve(prepared) => (
            &prepared.scene,
            Source::Solving({
                let mut session = args.saved.start(&gpu, prepared)?;
                args.solve.trace_session(&mut session);
                session
            }),
        ),
    };
    let solving = matches!(source, Source::Solving(_));
    let renderer = Renderer::new(
        &gpu,
        scene,
        source.hierarchy(),
        &args.image.render_settings(ImageArgs::VIEW_SUPERSAMPLE),
    )?;
    let (lo, hi) = scene.bounds();
    let pivot = if lo.is_finite() && hi.is_finite() {
        0.5 * (lo + hi)
    } else {
        DVec3::ZERO
    };

    let mut app = ViewApp {
        args,
        scene,
        gpu: gpu.clone(),
        orbit: Orbit::new(*renderer.camera(), pivot),
        renderer: Some(((args.image.width, args.image.height), renderer)),
        source,
        shown: None,
        solving,
        dirty: true,
        cursor: None,
        dragging: false,
        on_screen: None,
        screenshot_written: false,
        error: None,
    };
    event_loop
        .run_app(&mut app)
        .map_err(|e| anyhow!("window event loop: {e}"))?;
    // The surface goes before the window, both before the display connection.
    app.shown = None;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    miprad::session::check_validation(&gpu)?;
    println!(
        "{} shots, unshot fraction {:.5}",
        app.source.shots(),
        app.source.unshot_fraction()
    );
    if let Source::Solving(session) = &app.source {
        args.solve.write_trace(session, &gpu.name)?;
        if let Some(path) = &args.solve.report {
            session.report().write(path)?;
            println!("report written to {}", path.display());
        }
        args.saved.save(args.saved.capture(session))?;
    }
    Ok(())
}

/// What `view` loaded: a saved solution, or a scene to solve (one value per run, so the
/// variants' sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum Loaded {
    Saved((Scene, Hierarchy, miprad::solution::Solution)),
    Solve(super::solve::Prepared),
}

/// What the window shows: a solve in progress, or a saved solution (one value per run).
#[allow(clippy::large_enum_variant)]
enum Source<'s> {
    Solving(Session<'s>),
    Saved {
        hierarchy: &'s Hierarchy,
        shots: usize,
        unshot: f64,
    },
}

impl Source<'_> {
    fn hierarchy(&self) -> &Hierarchy {
        match self {
            Source::Solving(s) => &s.solver.hierarchy,
            Source::Saved { hierarchy, .. } => hierarchy,
        }
    }

    fn shots(&self) -> usize {
        match self {
            Source::Solving(s) => s.solver.history.len(),
            Source::Saved { shots, .. } => *shots,
        }
    }

    fn unshot_fraction(&self) -> f64 {
        match self {
            Source::Solving(s) => s.solver.unshot_fraction(),
            Source::Saved { unshot, .. } => *unshot,
        }
    }
}

/// Radians of orbit per pixel of mouse drag.
const ORBIT_RAD_PER_PX: f64 = 0.005;
/// Distance factor per wheel line (0.9: ten lines come about 2.9 times closer).
const ZOOM_PER_LINE: f64 = 0.9;
/// Highest elevation of the view direction above or below the horizon, so `up` stays usable.
const MAX_ELEVATION_DEG: f64 = 85.0;

/// The starting camera rotated rigidly about `pivot` (the scene's bounds centre): `yaw` about
/// the starting `up`, then `pitch` about the starting right axis, then the whole rig scaled
/// toward the pivot by `ZOOM_PER_LINE^zoom_lines`, which keeps the view direction. At rest it
/// is the starting camera exactly, so the first image equals `render`'s.
#[derive(Clone, Copy, Debug)]
struct Orbit {
    base: Camera,
    pivot: DVec3,
    yaw: f64,
    pitch: f64,
    zoom_lines: f64,
}

impl Orbit {
    fn new(base: Camera, pivot: DVec3) -> Orbit {
        Orbit {
            base,
            pivot,
            yaw: 0.0,
            pitch: 0.0,
            zoom_lines: 0.0,
        }
    }

    /// A drag of `(dx, dy)` pixels: the scene turns with the mouse.
    fn drag(&mut self, dx: f64, dy: f64) {
        self.yaw -= dx * ORBIT_RAD_PER_PX;
        let Ok((_, _, forward)) = miprad::render::camera_frame(&self.base) else {
            return;
        };
        let elevation = forward
            .dot(self.base.up.normalize())
            .clamp(-1.0, 1.0)
            .asin();
        let max = MAX_ELEVATION_DEG.to_radians();
        let pitch = self.pitch - dy * ORBIT_RAD_PER_PX;
        self.pitch = pitch.clamp((-max - elevation).min(0.0), (max - elevation).max(0.0));
    }

    /// `lines` wheel lines, positive toward the scene.
    fn zoom(&mut self, lines: f64) {
        self.zoom_lines = (self.zoom_lines + lines).clamp(-30.0, 30.0);
    }

    fn camera(&self) -> Camera {
        if self.yaw == 0.0 && self.pitch == 0.0 && self.zoom_lines == 0.0 {
            return self.base;
        }
        let Ok((right, _, _)) = miprad::render::camera_frame(&self.base) else {
            return self.base;
        };
        let q = DQuat::from_axis_angle(self.base.up.normalize(), self.yaw)
            * DQuat::from_axis_angle(right, self.pitch);
        let s = ZOOM_PER_LINE.powf(self.zoom_lines);
        let p = self.pivot;
        Camera {
            eye: p + s * (q * (self.base.eye - p)),
            target: p + s * (q * (self.base.target - p)),
            up: q * self.base.up,
            fov_y_deg: self.base.fov_y_deg,
        }
    }
}

/// The window and its presenter; the presenter (its surface) must drop first.
struct Shown {
    presenter: Presenter,
    window: Window,
}

struct ViewApp<'s> {
    args: &'s ViewArgs,
    scene: &'s Scene,
    gpu: miprad::vk::Gpu,
    source: Source<'s>,
    orbit: Orbit,
    /// The renderer and the image size it was built for (rebuilt when the window resizes).
    renderer: Option<((u32, u32), Renderer)>,
    shown: Option<Shown>,
    /// False once the solve has stopped.
    solving: bool,
    /// The image on screen is out of date.
    dirty: bool,
    /// The last cursor position in the window, and whether the left button is held.
    cursor: Option<(f64, f64)>,
    dragging: bool,
    /// The shot count and image of what is on screen.
    on_screen: Option<(usize, miprad::render::Image)>,
    screenshot_written: bool,
    error: Option<anyhow::Error>,
}

impl ViewApp<'_> {
    fn title(&self) -> String {
        format!(
            "miprad \u{2014} shot {}, unshot {:.4}{}",
            self.source.shots(),
            self.source.unshot_fraction(),
            if self.solving { "" } else { " (done)" }
        )
    }

    /// Renders the current state at the window's size and presents it.
    fn frame(&mut self) -> Result<()> {
        let title = self.title();
        let Some(shown) = self.shown.as_mut() else {
            return Ok(());
        };
        let (w, h) = shown.presenter.extent();
        if w == 0 || h == 0 {
            // Minimised: the next resize marks the image dirty again.
            self.dirty = false;
            return Ok(());
        }
        let camera = self.orbit.camera();
        if self
            .renderer
            .as_ref()
            .map(|(size, _)| *size != (w, h))
            .unwrap_or(true)
        {
            self.renderer = None;
            let rs = RenderSettings {
                width: w,
                height: h,
                camera: Some(camera),
                show_patches: self.args.image.show_patches,
                ambient: None,
                supersample: self
                    .args
                    .image
                    .supersample
                    .unwrap_or(ImageArgs::VIEW_SUPERSAMPLE),
            };
            let r = Renderer::new(&self.gpu, self.scene, self.source.hierarchy(), &rs)?;
            self.renderer = Some(((w, h), r));
        }
        let Some((_, renderer)) = self.renderer.as_mut() else {
            return Ok(());
        };
        renderer.set_camera(camera)?;
        let ambient = self.args.image.ambient(self.scene, self.source.hierarchy());
        renderer.set_ambient(ambient);
        let img = renderer.render(self.scene, self.source.hierarchy())?;
        let ev = self.args.image.exposure;
        let rgba: Vec<u8> = img
            .radiance
            .iter()
            .flat_map(|p| {
                [
                    tone_map(p[0], ev),
                    tone_map(p[1], ev),
                    tone_map(p[2], ev),
                    255,
                ]
            })
            .collect();
        match shown.presenter.present(&rgba, img.width, img.height)? {
            Presented::Shown => {
                self.dirty = false;
                self.on_screen = Some((self.source.shots(), img));
            }
            // Out of date: the swapchain was rebuilt; the next iteration renders again.
            Presented::Skipped => {}
        }
        shown.window.set_title(&title);
        Ok(())
    }

    /// One turn of the loop: a shot while solving, a frame when the image is stale, then the
    /// screenshot and exit checks. Returns true to exit.
    fn turn(&mut self) -> Result<bool> {
        let shots = self.source.shots();
        let limit = self.args.exit_after_shots;
        if let (true, false, Source::Solving(session)) =
            (self.solving, self.dirty, &mut self.source)
        {
            if session.solver.done() {
                self.solving = false;
                self.dirty = true;
            } else if limit.map(|k| shots < k).unwrap_or(true) {
                match session.solver.step()? {
                    Some(_) => session.solver.finish(),
                    None => self.solving = false,
                }
                self.dirty = true;
            }
        }
        if self.dirty {
            self.frame()?;
        }
        let shots = self.source.shots();
        let current = !self.dirty && self.on_screen.as_ref().map(|(n, _)| *n) == Some(shots);
        let reached = match limit {
            Some(k) => shots >= k || !self.solving,
            None => !self.solving,
        };
        if current && reached && !self.screenshot_written {
            if let (Some(path), Some((_, img))) = (&self.args.screenshot, &self.on_screen) {
                write_image(path, img, self.args.image.exposure)?;
                println!(
                    "screenshot after {shots} shots written to {}",
                    path.display()
                );
            }
            self.screenshot_written = true;
        }
        Ok(current && reached && limit.is_some())
    }
}

impl ApplicationHandler for ViewApp<'_> {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.shown.is_some() {
            return;
        }
        let result = (|| -> Result<Shown> {
            let attributes = Window::default_attributes()
                .with_title(self.title())
                .with_inner_size(PhysicalSize::new(
                    self.args.image.width,
                    self.args.image.height,
                ));
            let window = event_loop
                .create_window(attributes)
                .map_err(|e| anyhow!("cannot create a window: {e}"))?;
            let display = event_loop
                .display_handle()
                .map_err(|e| anyhow!("window display handle: {e}"))?
                .as_raw();
            let handle = window
                .window_handle()
                .map_err(|e| anyhow!("window handle: {e}"))?
                .as_raw();
            let size = window.inner_size();
            // SAFETY: the window is kept beside the presenter in `Shown` and dropped after it;
            // the display connection is winit's and lives for the process.
            let presenter =
                unsafe { Presenter::new(&self.gpu, display, handle, size.width, size.height)? };
            let id = match handle {
                RawWindowHandle::Xlib(h) => format!("X11 window 0x{:x}", h.window),
                RawWindowHandle::Xcb(h) => format!("X11 window 0x{:x}", h.window.get()),
                _ => "window".to_string(),
            };
            let (w, h) = presenter.extent();
            println!(
                "{id}, {w}x{h}, swapchain {} on {}",
                presenter.describe(),
                self.gpu.name
            );
            Ok(Shown { presenter, window })
        })();
        match result {
            Ok(s) => self.shown = Some(s),
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let result = (|| -> Result<()> {
            match event {
                WindowEvent::CloseRequested => event_loop.exit(),
                WindowEvent::KeyboardInput { event, .. } => {
                    let close = matches!(event.logical_key, Key::Named(NamedKey::Escape))
                        || matches!(&event.logical_key, Key::Character(c) if c.as_str() == "q");
                    if close && event.state == ElementState::Pressed {
                        event_loop.exit();
                    }
                }
                WindowEvent::Resized(size) => {
                    if let Some(s) = self.shown.as_mut() {
                        s.presenter.resize(size.width, size.height)?;
                    }
                    self.dirty = true;
                }
                WindowEvent::RedrawRequested => self.dirty = true,
                WindowEvent::MouseInput {
                    state,
                    button: MouseButton::Left,
                    ..
                } => self.dragging = state == ElementState::Pressed,
                WindowEvent::CursorMoved { position, .. } => {
                    if let (true, Some((x, y))) = (self.dragging, self.cursor) {
                        self.orbit.drag(position.x - x, position.y - y);
                        self.dirty = true;
                    }
                    self.cursor = Some((position.x, position.y));
                }
                WindowEvent::CursorLeft { .. } => self.cursor = None,
                WindowEvent::MouseWheel { delta, .. } => {
                    let lines = match delta {
                        MouseScrollDelta::LineDelta(_, y) => f64::from(y),
                        MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                    };
                    self.orbit.zoom(lines);
                    self.dirty = true;
                }
                _ => {}
            }
            Ok(())
        })();
        if let Err(e) = result {
            self.error = Some(e);
            event_loop.exit();
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        if self.error.is_some() || self.shown.is_none() {
            return;
        }
        match self.turn() {
            Ok(true) => event_loop.exit(),
            Ok(false) => event_loop.set_control_flow(if self.solving || self.dirty {
                ControlFlow::Poll
            } else {
                ControlFlow::Wait
            }),
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Camera {
        Camera {
            eye: DVec3::new(0.3, 0.4, 3.0),
            target: DVec3::new(0.1, 0.2, 0.0),
            up: DVec3::Y,
            fov_y_deg: 40.0,
        }
    }

    #[test]
    fn orbit_at_rest_is_the_starting_camera_exactly() {
        let o = Orbit::new(base(), DVec3::new(0.0, 0.5, 0.0));
        assert_eq!(o.camera(), base());
    }

    #[test]
    fn orbit_is_a_rigid_turn_about_the_pivot_and_zoom_keeps_the_direction() {
        let pivot = DVec3::new(0.0, 0.5, 0.0);
        let mut o = Orbit::new(base(), pivot);
        o.drag(120.0, -40.0);
        let c = o.camera();
        let b = base();
        assert!(((c.eye - pivot).length() - (b.eye - pivot).length()).abs() < 1e-12);
        assert!(((c.target - c.eye).length() - (b.target - b.eye).length()).abs() < 1e-12);
        assert!(miprad::render::camera_frame(&c).is_ok());
        let before = (c.target - c.eye).normalize();
        o.zoom(3.0);
        let z = o.camera();
        assert!(((z.target - z.eye).normalize() - before).length() < 1e-12);
        let expected = ZOOM_PER_LINE.powi(3) * (c.eye - pivot).length();
        assert!(((z.eye - pivot).length() - expected).abs() < 1e-12);
        // Dragging far past the pole stops short of it.
        o.drag(0.0, -1e6);
        let (_, _, f) = miprad::render::camera_frame(&o.camera()).unwrap();
        assert!(f.dot(DVec3::Y).abs() <= MAX_ELEVATION_DEG.to_radians().sin() + 1e-9);
    }
}
