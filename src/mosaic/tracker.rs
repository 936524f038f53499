//! Point trackers (thesis section 4.2, Eq. 1-3): an odd-sized template cut around a point, found
//! again in the next frame by exhaustive SSE search in a window, refined to subpixel precision, and
//! removed when its best match is too poor.
//!
//! The subpixel step is a [`Subpixel`] choice so that the thesis' inverse-SSE weighting can be
//! compared with better estimators.

use nalgebra::Vector2;

use super::sse::{max_window, sse_window, Window};

/// How the integer SSE minimum is refined to subpixel precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Subpixel {
    /// None: the integer minimum.
    Integer,
    /// The thesis' Eq. 2-3: average of the minimum and its smaller neighbour weighted by inverse SSE.
    InverseSse,
    /// A parabola through the minimum and both neighbours, per axis.
    Parabola,
}

/// One live tracker: the template centre (integer pixel of the frame the template was cut from).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracker {
    /// Stable identifier, for diagnostics.
    pub id: u64,
    pub x: i32,
    pub y: i32,
    /// Frames this tracker has been tracked.
    pub age: u32,
}

/// A tracker's measurement in the new frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackMatch {
    /// Index into the tracker set.
    pub index: usize,
    /// Template centre in the previous frame.
    pub from: Vector2<f64>,
    /// Refined position in the new frame.
    pub to: Vector2<f64>,
    /// Mean squared error per template pixel at the integer minimum.
    pub mse: f32,
}

/// Why a tracker was dropped during a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrackLosses {
    /// The search window left the frame.
    pub left_view: u32,
    /// The best match was above the SSE threshold.
    pub poor_match: u32,
    /// The best match was on the search window's edge: the true minimum is probably outside.
    pub edge_minimum: u32,
}

/// All trackers of the engine with their templates in one arena (no per-tracker allocation).
#[derive(Debug, Clone)]
pub struct TrackerSet {
    n: usize,
    radius: usize,
    max_mse: f32,
    subpixel: Subpixel,
    trackers: Vec<Tracker>,
    templates: Vec<u8>,
    sse: Vec<u32>,
    next_id: u64,
    keep: Vec<bool>,
}

impl TrackerSet {
    /// `template_size` odd, `search_radius` in pixels, `max_mse` per template pixel.
    pub fn new(
        template_size: usize,
        search_radius: usize,
        max_mse: f32,
        subpixel: Subpixel,
    ) -> Self {
        let n = template_size | 1;
        let radius = search_radius.min((max_window(n) - 1) / 2);
        TrackerSet {
            n,
            radius,
            max_mse,
            subpixel,
            trackers: Vec::new(),
            templates: Vec::new(),
            sse: Vec::new(),
            next_id: 0,
            keep: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.trackers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trackers.is_empty()
    }

    pub fn trackers(&self) -> &[Tracker] {
        &self.trackers
    }

    pub fn template_size(&self) -> usize {
        self.n
    }

    pub fn search_radius(&self) -> usize {
        self.radius
    }

    pub fn clear(&mut self) {
        self.trackers.clear();
        self.templates.clear();
    }

    /// Positions of live trackers, for keeping new corners away from them.
    pub fn positions_into(&self, out: &mut Vec<(f32, f32)>) {
        out.clear();
        out.extend(self.trackers.iter().map(|t| (t.x as f32, t.y as f32)));
    }

    /// Adds a tracker with its template cut from `gray` around `(x, y)`; false when the template
    /// would leave the frame.
    pub fn add(&mut self, gray: &[u8], width: usize, height: usize, x: i32, y: i32) -> bool {
        let h = (self.n / 2) as i32;
        if x < h || y < h || x + h >= width as i32 || y + h >= height as i32 {
            return false;
        }
        let start = self.templates.len();
        self.templates.resize(start + self.n * self.n, 0);
        cut_template(
            gray,
            width,
            x as usize,
            y as usize,
            self.n,
            &mut self.templates[start..],
        );
        self.trackers.push(Tracker {
            id: self.next_id,
            x,
            y,
            age: 0,
        });
        self.next_id += 1;
        true
    }

    /// Searches every tracker in the new frame around `predict(x, y)` and writes the matches that
    /// pass the SSE threshold to `out`; trackers that fail are flagged for removal by
    /// [`TrackerSet::retain_and_refresh`].
    pub fn track<F>(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        predict: F,
        out: &mut Vec<TrackMatch>,
    ) -> TrackLosses
    where
        F: FnMut(f64, f64) -> (f64, f64),
    {
        self.track_within(gray, width, height, self.radius, predict, out)
    }

    /// As [`TrackerSet::track`] with another search radius (a wider one to acquire motion when no
    /// prediction exists yet).
    pub fn track_within<F>(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        radius: usize,
        mut predict: F,
        out: &mut Vec<TrackMatch>,
    ) -> TrackLosses
    where
        F: FnMut(f64, f64) -> (f64, f64),
    {
        out.clear();
        let mut losses = TrackLosses::default();
        let (n, r) = (self.n, radius.min((max_window(self.n) - 1) / 2) as i64);
        let h = (n / 2) as i64;
        let area = (n * n) as f32;
        for (index, t) in self.trackers.iter().enumerate() {
            let (px, py) = predict(t.x as f64, t.y as f64);
            if !px.is_finite() || !py.is_finite() {
                losses.left_view += 1;
                continue;
            }
            let (cx, cy) = (px.round() as i64, py.round() as i64);
            // Clip the candidate range to centres whose template fits in the frame, keeping one
            // extra candidate on each side for the subpixel neighbours where possible.
            let lo_x = (cx - r).max(h);
            let hi_x = (cx + r).min(width as i64 - 1 - h);
            let lo_y = (cy - r).max(h);
            let hi_y = (cy + r).min(height as i64 - 1 - h);
            if hi_x - lo_x < 2 || hi_y - lo_y < 2 {
                losses.left_view += 1;
                continue;
            }
            let win = Window {
                x0: lo_x as usize,
                y0: lo_y as usize,
                wx: (hi_x - lo_x + 1) as usize,
                wy: (hi_y - lo_y + 1) as usize,
            };
            let template = &self.templates[index * n * n..(index + 1) * n * n];
            sse_window(gray, width, template, n, win, &mut self.sse);
            let (mut best, mut bi) = (u32::MAX, 0usize);
            for (i, &e) in self.sse.iter().enumerate() {
                if e < best {
                    best = e;
                    bi = i;
                }
            }
            let (bx, by) = (bi % win.wx, bi / win.wx);
            // A minimum on the clipped window's edge is where the point left the view.
            if (bx == 0 && lo_x > cx - r)
                || (bx + 1 == win.wx && hi_x < cx + r)
                || (by == 0 && lo_y > cy - r)
                || (by + 1 == win.wy && hi_y < cy + r)
            {
                losses.left_view += 1;
                continue;
            }
            let mse = best as f32 / area;
            if mse > self.max_mse {
                losses.poor_match += 1;
                continue;
            }
            let at = |x: usize, y: usize| self.sse[y * win.wx + x] as f64;
            let fx = refine_axis(
                self.subpixel,
                (bx > 0).then(|| at(bx - 1, by)),
                at(bx, by),
                (bx + 1 < win.wx).then(|| at(bx + 1, by)),
            );
            let fy = refine_axis(
                self.subpixel,
                (by > 0).then(|| at(bx, by - 1)),
                at(bx, by),
                (by + 1 < win.wy).then(|| at(bx, by + 1)),
            );
            out.push(TrackMatch {
                index,
                from: Vector2::new(t.x as f64, t.y as f64),
                to: Vector2::new((win.x0 + bx) as f64 + fx, (win.y0 + by) as f64 + fy),
                mse,
            });
        }
        losses
    }

    /// Keeps the trackers whose index is flagged in `keep_positions` (index -> new position) and
    /// re-cuts their templates from the new frame at the rounded new position (the thesis'
    /// frame-to-frame template refresh). Trackers without a position are removed.
    pub fn retain_and_refresh(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        survivors: &[(usize, Vector2<f64>)],
    ) {
        let (n, h) = (self.n, (self.n / 2) as i32);
        self.keep.clear();
        self.keep.resize(self.trackers.len(), false);
        let mut w = 0usize;
        // Survivors come in index order from the caller's match list; compact in place.
        for &(index, pos) in survivors {
            let (x, y) = (pos.x.round() as i32, pos.y.round() as i32);
            if index >= self.trackers.len()
                || x < h
                || y < h
                || x + h >= width as i32
                || y + h >= height as i32
            {
                continue;
            }
            let mut t = self.trackers[index];
            t.x = x;
            t.y = y;
            t.age += 1;
            self.trackers[w] = t;
            cut_template(
                gray,
                width,
                x as usize,
                y as usize,
                n,
                &mut self.templates[w * n * n..(w + 1) * n * n],
            );
            w += 1;
        }
        self.trackers.truncate(w);
        self.templates.truncate(w * n * n);
    }
}

fn cut_template(gray: &[u8], width: usize, x: usize, y: usize, n: usize, out: &mut [u8]) {
    let h = n / 2;
    for j in 0..n {
        let row = (y + j - h) * width + x - h;
        out[j * n..(j + 1) * n].copy_from_slice(&gray[row..row + n]);
    }
}

/// Subpixel offset of the minimum along one axis from the SSE at -1, 0, +1 (missing neighbours at
/// the window's edge give no refinement towards them).
pub fn refine_axis(method: Subpixel, minus: Option<f64>, e0: f64, plus: Option<f64>) -> f64 {
    match method {
        Subpixel::Integer => 0.0,
        Subpixel::InverseSse => {
            // Eq. 2-3: towards the smaller neighbour, weights 1/E. An exact match (E = 0) stays put.
            let (side, e1) = match (minus, plus) {
                (Some(m), Some(p)) if m < p => (-1.0, m),
                (Some(_), Some(p)) => (1.0, p),
                (Some(m), None) => (-1.0, m),
                (None, Some(p)) => (1.0, p),
                (None, None) => return 0.0,
            };
            if e0 <= 0.0 {
                return 0.0;
            }
            let (w0, w1) = (1.0 / e0, 1.0 / e1.max(f64::MIN_POSITIVE));
            side * w1 / (w0 + w1)
        }
        Subpixel::Parabola => match (minus, plus) {
            (Some(m), Some(p)) => {
                let denom = m - 2.0 * e0 + p;
                if denom <= 0.0 {
                    0.0
                } else {
                    (0.5 * (m - p) / denom).clamp(-0.5, 0.5)
                }
            }
            _ => 0.0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize, shift_x: f64, shift_y: f64) -> Vec<u8> {
        // A smooth band-limited pattern sampled at a known subpixel shift.
        (0..w * h)
            .map(|i| {
                let x = (i % w) as f64 - shift_x;
                let y = (i / w) as f64 - shift_y;
                let v = 128.0
                    + 50.0 * (0.31 * x + 0.2 * y).sin()
                    + 40.0 * (0.17 * x - 0.43 * y).cos()
                    + 20.0 * (0.52 * x + 0.11 * y).sin();
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn integer_shift_found_exactly() {
        let (w, h) = (96, 80);
        let a = texture(w, h, 0.0, 0.0);
        let b = texture(w, h, 3.0, -2.0);
        let mut set = TrackerSet::new(11, 6, 100.0, Subpixel::InverseSse);
        assert!(set.add(&a, w, h, 40, 40));
        let mut out = Vec::new();
        let losses = set.track(&b, w, h, |x, y| (x, y), &mut out);
        assert_eq!(losses, TrackLosses::default());
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].to, Vector2::new(43.0, 38.0));
        assert_eq!(out[0].mse, 0.0);
    }

    /// Known subpixel shifts: the inverse-SSE estimate moves towards the truth but is biased
    /// towards the integer position; the parabola is closer.
    #[test]
    fn subpixel_refinement_on_known_shift() {
        let (w, h) = (96, 80);
        let a = texture(w, h, 0.0, 0.0);
        for &frac in &[0.2, 0.3, 0.5, 0.7] {
            let b = texture(w, h, 2.0 + frac, 0.0);
            let mut errs = Vec::new();
            for method in [Subpixel::Integer, Subpixel::InverseSse, Subpixel::Parabola] {
                let mut set = TrackerSet::new(15, 5, 1000.0, method);
                set.add(&a, w, h, 48, 40);
                let mut out = Vec::new();
                set.track(&b, w, h, |x, y| (x, y), &mut out);
                errs.push((out[0].to.x - (50.0 + frac)).abs());
            }
            assert!(
                errs[1] <= errs[0] + 1e-9,
                "frac {frac}: inverse SSE no better than integer: {errs:?}"
            );
            assert!(errs[2] < 0.12, "frac {frac}: parabola error {errs:?}");
        }
    }

    #[test]
    fn inverse_sse_formula() {
        // E(x~)=10, E(x~-1)=30, E(x~+1)=90: towards -1 with weights 1/10 and 1/30 -> -0.25.
        let d = refine_axis(Subpixel::InverseSse, Some(30.0), 10.0, Some(90.0));
        assert!((d + 0.25).abs() < 1e-12);
        assert_eq!(
            refine_axis(Subpixel::InverseSse, Some(5.0), 0.0, Some(5.0)),
            0.0
        );
        let p = refine_axis(Subpixel::Parabola, Some(4.0), 1.0, Some(4.0));
        assert_eq!(p, 0.0);
    }

    #[test]
    fn poor_match_and_left_view_remove_trackers() {
        let (w, h) = (96, 80);
        let a = texture(w, h, 0.0, 0.0);
        let noise: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        let mut set = TrackerSet::new(11, 4, 50.0, Subpixel::InverseSse);
        set.add(&a, w, h, 40, 40);
        set.add(&a, w, h, 8, 40);
        let mut out = Vec::new();
        let losses = set.track(&noise, w, h, |x, y| (x, y), &mut out);
        assert_eq!(losses.poor_match, 2);
        assert!(out.is_empty());
        // The second tracker is predicted to move off the left edge.
        let mut set = TrackerSet::new(11, 4, 50.0, Subpixel::InverseSse);
        set.add(&a, w, h, 8, 40);
        let losses = set.track(&a, w, h, |x, y| (x - 10.0, y), &mut out);
        assert_eq!(losses.left_view, 1);
        assert!(out.is_empty());
    }

    #[test]
    fn refresh_compacts_and_recuts() {
        let (w, h) = (96, 80);
        let a = texture(w, h, 0.0, 0.0);
        let b = texture(w, h, 1.0, 1.0);
        let mut set = TrackerSet::new(9, 4, 100.0, Subpixel::Integer);
        for x in [20, 40, 60] {
            set.add(&a, w, h, x, 40);
        }
        let mut out = Vec::new();
        set.track(&b, w, h, |x, y| (x, y), &mut out);
        let survivors: Vec<_> = out
            .iter()
            .filter(|m| m.index != 1)
            .map(|m| (m.index, m.to))
            .collect();
        set.retain_and_refresh(&b, w, h, &survivors);
        assert_eq!(set.len(), 2);
        assert_eq!((set.trackers()[1].x, set.trackers()[1].y), (61, 41));
        // The refreshed template matches the new frame exactly at its own position.
        set.track(&b, w, h, |x, y| (x, y), &mut out);
        assert!(out.iter().all(|m| m.mse == 0.0 && m.to == m.from));
    }
}
