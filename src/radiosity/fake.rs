//! A [`Hemicube`] without a GPU: it returns pixel grids made by hand and records the shots it
//! was asked for, so that the decode and the solver can be tested on any machine, with expected
//! values worked out independently of a rasteriser.
//!
//! A [`Grid`] is one `3R x R` image in the layout of [`crate::radiosity::hemicube`], painted
//! pixel by pixel or rectangle by rectangle with the values a backend writes ([`pixel`]). A
//! [`FakeHemicube`] makes one grid per shot, from a closure of the [`Shot`] or from a queue,
//! and logs every request in a [`RequestLog`] that the test keeps after the solver has taken the
//! hemicube.

use crate::error::Result;
use crate::radiosity::cull::Culling;
use crate::radiosity::hemicube::{pixel_count, Hemicube, Readback, RenderTiming, Shot};
use crate::radiosity::node::NodeId;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::ops::Range;
use std::rc::Rc;

/// The pixel a backend writes for `node` of `polygon` whose analytic form factor is `ff`:
/// `[polygon + 1, position, level, ff]`.
pub fn pixel(polygon: usize, node: NodeId, ff: f32) -> [f32; 4] {
    [
        (polygon + 1) as f32,
        node.position() as f32,
        f32::from(node.level),
        ff,
    ]
}

/// One hand-made `3R x R` read-back image; every pixel starts empty (`[0; 4]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    res: u32,
    pixels: Vec<[f32; 4]>,
}

impl Grid {
    /// An empty image of resolution `res` (even, at least 2, as the hemicube requires).
    pub fn new(res: u32) -> Grid {
        assert!(
            res >= 2 && res.is_multiple_of(2),
            "hemicube resolution {res} must be even"
        );
        Grid {
            res,
            pixels: vec![[0.0; 4]; pixel_count(res)],
        }
    }

    pub fn res(&self) -> u32 {
        self.res
    }

    pub fn pixels(&self) -> &[[f32; 4]] {
        &self.pixels
    }

    /// Sets the pixel at column `x`, row `y` of the whole image.
    pub fn set(&mut self, x: u32, y: u32, value: [f32; 4]) -> &mut Grid {
        self.fill(x..x + 1, y..y + 1, value)
    }

    /// Sets every pixel of columns `x` and rows `y` of the whole image.
    pub fn fill(&mut self, x: Range<u32>, y: Range<u32>, value: [f32; 4]) -> &mut Grid {
        let w = 3 * self.res;
        assert!(
            x.end <= w && y.end <= self.res,
            "rectangle {x:?} x {y:?} outside the {w} x {} image",
            self.res
        );
        for row in y {
            for col in x.clone() {
                self.pixels[(row * w + col) as usize] = value;
            }
        }
        self
    }

    /// Sets every pixel of the image.
    pub fn fill_all(&mut self, value: [f32; 4]) -> &mut Grid {
        self.pixels.fill(value);
        self
    }

    /// The grid as a backend would return it, with zero timings.
    pub fn readback(&self) -> Readback<'_> {
        Readback {
            res: self.res,
            pixels: &self.pixels,
            timing: RenderTiming::default(),
        }
    }
}

/// One render a [`FakeHemicube`] was asked for.
#[derive(Clone, Debug)]
pub struct Request {
    pub shot: Shot,
    /// The culling passed to [`Hemicube::render_culled`]; `None` for [`Hemicube::render`].
    pub culling: Option<Culling>,
}

/// The requests of a [`FakeHemicube`], shared: clones see the same log.
#[derive(Clone, Debug, Default)]
pub struct RequestLog(Rc<RefCell<Vec<Request>>>);

impl RequestLog {
    /// Every request so far, in order.
    pub fn requests(&self) -> Vec<Request> {
        self.0.borrow().clone()
    }

    /// The shots asked for so far, in order.
    pub fn shots(&self) -> Vec<Shot> {
        self.0.borrow().iter().map(|r| r.shot.clone()).collect()
    }

    pub fn len(&self) -> usize {
        self.0.borrow().len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.borrow().is_empty()
    }
}

enum Source<'a> {
    Closure(Box<dyn FnMut(&Shot) -> Grid + 'a>),
    Queue(VecDeque<Grid>),
}

/// A hemicube that answers each shot with a hand-made [`Grid`].
///
/// It panics on a grid whose resolution is not the shot's and on a render after the queue ran
/// out: both are mistakes of the test that built it, which then fails at once instead of
/// decoding the wrong image.
pub struct FakeHemicube<'a> {
    max_res: u32,
    source: Source<'a>,
    current: Option<Grid>,
    log: RequestLog,
    /// What [`Hemicube::batch_capacity`] reports (1 unless [`FakeHemicube::with_batch`]).
    batch: usize,
    /// Whether it draws ahead ([`FakeHemicube::drawing_ahead`]), and the pixels of the batch
    /// submitted and not yet collected.
    ahead: bool,
    submitted: Option<Vec<[f32; 4]>>,
}

impl<'a> FakeHemicube<'a> {
    /// Answers every shot with `make(shot)`; `max_res` is what [`Hemicube::max_res`] reports.
    pub fn from_fn(max_res: u32, make: impl FnMut(&Shot) -> Grid + 'a) -> FakeHemicube<'a> {
        FakeHemicube {
            max_res,
            source: Source::Closure(Box::new(make)),
            current: None,
            log: RequestLog::default(),
            batch: 1,
            ahead: false,
            submitted: None,
        }
    }

    /// Answers the shots with `grids` in order, one each.
    pub fn from_grids(max_res: u32, grids: impl IntoIterator<Item = Grid>) -> FakeHemicube<'a> {
        FakeHemicube {
            max_res,
            source: Source::Queue(grids.into_iter().collect()),
            current: None,
            log: RequestLog::default(),
            batch: 1,
            ahead: false,
            submitted: None,
        }
    }

    /// Reports a batch capacity of `n` shots at every resolution, so the solver batches its
    /// shots ([`Hemicube::render_batch`]'s default renders them one after another, in order).
    pub fn with_batch(mut self, n: usize) -> FakeHemicube<'a> {
        self.batch = n;
        self
    }

    /// Draws ahead ([`Hemicube::draws_ahead`]): a submitted batch is answered at once, in
    /// order, and its pixels held until collected.
    pub fn drawing_ahead(mut self) -> FakeHemicube<'a> {
        self.ahead = true;
        self
    }

    /// The log of requests, to keep after the fake is moved into a solver.
    pub fn log(&self) -> RequestLog {
        self.log.clone()
    }

    fn answer(&mut self, shot: &Shot, culling: Option<&Culling>) -> Result<Readback<'_>> {
        self.log.0.borrow_mut().push(Request {
            shot: shot.clone(),
            culling: culling.cloned(),
        });
        let index = self.log.len() - 1;
        let grid = match &mut self.source {
            Source::Closure(make) => make(shot),
            Source::Queue(queue) => queue
                .pop_front()
                .unwrap_or_else(|| panic!("fake hemicube: no grid left for shot {index}")),
        };
        assert_eq!(
            grid.res, shot.res,
            "fake hemicube: shot {index} asks for R = {} but its grid has R = {}",
            shot.res, grid.res
        );
        Ok(self.current.insert(grid).readback())
    }
}

impl Hemicube for FakeHemicube<'_> {
    fn render(&mut self, shot: &Shot) -> Result<Readback<'_>> {
        self.answer(shot, None)
    }

    fn render_culled(&mut self, shot: &Shot, culling: &Culling) -> Result<Readback<'_>> {
        self.answer(shot, Some(culling))
    }

    fn max_res(&self) -> u32 {
        self.max_res
    }

    fn batch_capacity(&self, _res: u32) -> usize {
        self.batch
    }

    fn draws_ahead(&self) -> bool {
        self.ahead
    }

    fn submit_batch(&mut self, shots: &[(Shot, Option<Culling>)]) -> Result<()> {
        assert!(
            self.ahead,
            "fake hemicube: a batch submitted to a fake that does not draw ahead"
        );
        assert!(
            self.submitted.is_none(),
            "fake hemicube: two batches in flight"
        );
        let mut out = Vec::new();
        self.render_batch(shots, &mut out)?;
        self.submitted = Some(out);
        Ok(())
    }

    fn collect_batch(&mut self, out: &mut Vec<[f32; 4]>) -> Result<RenderTiming> {
        let pixels = self
            .submitted
            .take()
            .unwrap_or_else(|| panic!("fake hemicube: nothing in flight to collect"));
        out.extend(pixels);
        Ok(RenderTiming::default())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn shot(res: u32) -> Shot {
        Shot {
            polygon: 3,
            node: NodeId::new(1, 1, 0),
            corners: [DVec3::ZERO; 4],
            centre: DVec3::ZERO,
            normal: DVec3::Z,
            tangent: DVec3::X,
            res,
            area: 0.25,
        }
    }

    #[test]
    fn pixels_carry_the_id_encoding_and_grids_paint_the_layout() {
        // Node (2, 3, 1): position 1 * 4 + 3 = 7.
        assert_eq!(pixel(4, NodeId::new(2, 3, 1), 0.5), [5.0, 7.0, 2.0, 0.5]);
        let mut g = Grid::new(4);
        assert_eq!(g.pixels().len(), 48);
        g.fill(1..3, 2..4, [1.0; 4]).set(11, 0, [2.0; 4]);
        let painted: Vec<usize> = (0..48).filter(|&i| g.pixels()[i] != [0.0; 4]).collect();
        // Rows are 12 pixels wide: (1,2), (2,2), (1,3), (2,3) and (11,0).
        assert_eq!(painted, vec![11, 25, 26, 37, 38]);
        assert_eq!(g.readback().res, 4);
    }

    #[test]
    fn the_fake_answers_in_order_and_logs_every_request() {
        let mut a = Grid::new(8);
        a.set(0, 0, [1.0, 0.0, 0.0, 0.5]);
        let mut fake = FakeHemicube::from_grids(16, [a.clone(), Grid::new(8)]);
        let log = fake.log();
        assert_eq!(fake.max_res(), 16);
        assert_eq!(fake.render(&shot(8)).unwrap().pixels, a.pixels());
        let culling = Culling::default();
        assert!(fake.render_culled(&shot(8), &culling).is_ok());
        let r = log.requests();
        assert_eq!(r.len(), 2);
        assert!(r[0].culling.is_none() && r[1].culling.is_some());
        assert_eq!(r[1].shot.node, NodeId::new(1, 1, 0));

        let mut seen = Vec::new();
        let mut fake = FakeHemicube::from_fn(16, |s: &Shot| {
            seen.push(s.res);
            Grid::new(8)
        });
        assert!(fake.render(&shot(8)).is_ok());
        assert!(fake.render(&shot(8)).is_ok());
        drop(fake);
        assert_eq!(seen, vec![8, 8]);
    }

    #[test]
    #[should_panic(expected = "no grid left for shot 1")]
    fn an_empty_queue_panics() {
        let mut fake = FakeHemicube::from_grids(8, [Grid::new(8)]);
        let _ = fake.render(&shot(8));
        let _ = fake.render(&shot(8));
    }

    #[test]
    #[should_panic(expected = "asks for R = 16 but its grid has R = 8")]
    fn a_grid_of_the_wrong_resolution_panics() {
        let mut fake = FakeHemicube::from_fn(16, |_: &Shot| Grid::new(8));
        let _ = fake.render(&shot(16));
    }
}
