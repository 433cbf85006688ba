//! When darks and whites are taken, and what they cost.
//!
//! Pure (layer 1, beside the plan). A white belongs to an incidence and is
//! good for `white_recheck_s`; a dark belongs to an integration time and is
//! good for `dark_max_age_s`. A dark needs only the shutter, so it costs its
//! scan wherever it is taken, and is taken when a scan first needs it. (A
//! dark taken during a move would hide its scan time, but the moment it was
//! taken, and with drift its counts, would then depend on how many retries
//! the link needed: a faulty link would no longer measure what a clean one
//! does.) A white
//! needs a move and the standard in the beam; `[references] schedule` says
//! when whites are taken:
//!
//! - **passes** (the default): before each run of points of one orientation,
//!   the whites the run will need (none yet, or one that would be older
//!   than `white_recheck_s`, less [`AGE_MARGIN_S`], by the run's last point
//!   at that incidence; an incidence further ahead than the re-check age is
//!   left until its point comes) are taken together, in
//!   one pass along the incidences with the white standard put in the beam
//!   once, instead of each on its own detour from wherever the sweep is when
//!   its incidence comes up. A white that still expires inside a run is
//!   taken when its point comes, as on demand.
//! - **on-demand**: each white when a point at its incidence finds none
//!   fresh; as sessions recorded before the setting existed were measured.
//!
//! The runner takes its passes from [`whites_due`] at the instrument's
//! clock; [`Timeline`] plays the same policy on the plan's timing model, for
//! the plan's and the adaptive sweep's estimates.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use super::plan::{HOME, Point, SweepConfig, move_time, route};
use crate::units::phase_angle;

/// When whites are taken (`[references] schedule`); darks are taken when a scan first needs one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceSchedule {
    /// The whites a run of one orientation needs, in one pass before it.
    #[default]
    Passes,
    /// Each white when a point first needs it.
    OnDemand,
}

/// Whites are kept per incidence, to 1 mdeg.
pub fn white_key(inc: f64) -> i64 {
    (inc * 1000.0).round() as i64
}

/// Bytes of a scan's exchanges on a GSP ASCII v1 link (move, read-back, scan
/// and its alert, the fetched 41 values) whose time the sweep waits for: on
/// GSP-SIM at 38 400 baud the default grid takes 0.141 s a scan more than on
/// an ideal link (the status polls of a move cross the link while it runs).
pub const POINT_BYTES: f64 = 540.0;
/// Of those, the bytes whose time fetching during the next move hides: at
/// most 0.110 s an overlapped point on GSP-SIM at 38 400 baud (0.109 s
/// averaged over the default grid, where some points are not overlapped).
pub const OVERLAPPED_BYTES: f64 = 424.0;

/// Whether a white taken at `taken_s` is still good at `at_s` (seconds on one
/// clock), re-checked after `recheck_s`: the one rule the runner, the plan's
/// timeline and the white passes all judge by.
pub fn fresh(taken_s: f64, at_s: f64, recheck_s: f64) -> bool {
    at_s - taken_s <= recheck_s
}

/// A reference this close to its age limit is not counted on: the sweep's
/// own timing is an estimate, and a point should not have to leave for a new one.
pub const AGE_MARGIN_S: f64 = 60.0;

/// The runs of consecutive points of one orientation.
pub fn runs(points: &[Point]) -> impl Iterator<Item = &[Point]> {
    points.chunk_by(|a, b| a.orientation == b.orientation)
}

/// Instrument seconds by the plan's timing model, and where references are taken.
#[derive(Debug, Clone, Copy)]
pub struct Clock<'a> {
    cfg: &'a SweepConfig,
    clear: f64,
    scan_s: f64,
    byte_s: f64,
    /// Whether a move that would pass the source goes round it (false where the arms pass each other).
    round_the_source: bool,
}

impl<'a> Clock<'a> {
    /// The clock of `cfg`'s timing model.
    pub fn new(cfg: &'a SweepConfig) -> Clock<'a> {
        Clock {
            cfg,
            clear: cfg.geometry.occlusion_min_deg + cfg.geometry.occlusion_margin_deg.max(0.0),
            scan_s: cfg.scan_s(),
            byte_s: match cfg.timing.link_baud {
                0 => 0.0,
                baud => 10.0 / f64::from(baud),
            },
            round_the_source: true,
        }
    }

    /// This clock with moves that go straight past the source where `straight`:
    /// an instrument whose arms pass each other (a rig with `arms_can_pass` and
    /// no tilt axis, [`crate::instrument::Instrument::goes_round_the_source`]
    /// false), as the runner moves it; round it otherwise.
    pub fn going_straight(self, straight: bool) -> Clock<'a> {
        Clock {
            round_the_source: !straight,
            ..self
        }
    }

    /// The waypoints round the source from `a` to `b`: none where the straight
    /// path is clear, or on an instrument whose arms pass each other.
    pub fn route(&self, a: &[f64; 4], b: &[f64; 4]) -> Vec<[f64; 4]> {
        if self.round_the_source {
            route(a, b, self.clear, self.cfg.geometry.detour_tilt_deg)
        } else {
            Vec::new()
        }
    }

    /// This clock with its scans and their exchanges `k` times as long, the
    /// moves as they were: the timing model fitted to a rig, whose detector
    /// (a PR-655's adaptive exposures, light then dark) it does not describe.
    pub fn with_scans_scaled(self, k: f64) -> Clock<'a> {
        Clock {
            scan_s: self.scan_s * k,
            byte_s: self.byte_s * k,
            ..self
        }
    }

    /// Closest the detector may come to the source, degrees.
    pub fn clear(&self) -> f64 {
        self.clear
    }

    /// Seconds one scan takes at the configured exposure.
    pub fn scan_s(&self) -> f64 {
        self.scan_s
    }

    /// Seconds a scan's exchanges take on the link (`[timing] link_baud`; none on an ideal one).
    pub fn wire_s(&self) -> f64 {
        POINT_BYTES * self.byte_s
    }

    /// Seconds of motion from `a` to `b`, round the source where the straight path would pass it.
    pub fn travel_s(&self, a: &[f64; 4], b: &[f64; 4]) -> f64 {
        let t = &self.cfg.timing;
        let mut s = 0.0;
        let mut from = *a;
        for w in self.route(a, b) {
            s += move_time(t, &from, &w);
            from = w;
        }
        s + move_time(t, &from, b)
    }

    /// Where the white for incidence `inc` is measured: at `white_view_deg`,
    /// or just past the source on the specular side where that is too near it.
    pub fn white_pose(&self, inc: f64, orientation: f64) -> [f64; 4] {
        let v = self.cfg.references.white_view_deg;
        let view = if phase_angle(inc, v, 0.0) >= self.clear + 1.0 {
            v
        } else {
            (-inc + self.clear + 5.0).min(85.0)
        };
        [inc, view, 0.0, orientation]
    }

    /// Estimated seconds from `now` at which each point of `run` is measured, starting at `at`.
    fn etas(&self, at: [f64; 4], run: &[Point], now: f64) -> Vec<f64> {
        let mut t = now;
        let mut pos = at;
        run.iter()
            .map(|p| {
                t += self.travel_s(&pos, &p.pose()) + self.scan_s + self.wire_s();
                pos = p.pose();
                t
            })
            .collect()
    }
}

/// The incidences whose whites must be taken before `run` (starting at
/// `at`, at time `now`), in the order a pass from `at` takes them: those
/// with no white yet (`taken` gives the time of an incidence's white by its
/// [`white_key`]), or whose white would be older than `white_recheck_s` by
/// the run's last point at that incidence. An incidence whose first point is
/// further off than the re-check age is left to be taken when it comes.
pub fn whites_due(
    clock: &Clock,
    at: [f64; 4],
    run: &[Point],
    now: f64,
    taken: impl Fn(i64) -> Option<f64>,
) -> Vec<f64> {
    let recheck = clock.cfg.references.white_recheck_s;
    // incidence → (first, last) estimated times of its points in the run.
    let mut span: Vec<(f64, f64, f64)> = Vec::new();
    for (p, t) in run.iter().zip(clock.etas(at, run, now)) {
        match span.iter_mut().find(|s| white_key(s.0) == white_key(p.inc)) {
            Some(s) => s.2 = t,
            None => span.push((p.inc, t, t)),
        }
    }
    let mut due: Vec<f64> = span
        .into_iter()
        .filter(|&(inc, first, last)| {
            first - now <= recheck - AGE_MARGIN_S
                && taken(white_key(inc)).is_none_or(|w| !fresh(w, last + AGE_MARGIN_S, recheck))
        })
        .map(|s| s.0)
        .collect();
    due.sort_by(f64::total_cmp);
    if let (Some(lo), Some(hi)) = (due.first(), due.last())
        && (at[0] - hi).abs() < (at[0] - lo).abs()
    {
        due.reverse();
    }
    due
}

/// The reference policy played on the plan's timing model: where the
/// instrument is and when, and the references it has taken.
#[derive(Debug, Clone)]
pub struct Timeline<'a> {
    clock: Clock<'a>,
    /// Seconds since the start (after the warm-up).
    pub t: f64,
    at: [f64; 4],
    whites: HashMap<i64, f64>,
    dark: Option<f64>,
    /// Seconds of the last point's fetch the next move may hide (`fetch_during_move`).
    fetch_s: f64,
    /// Whites taken.
    pub whites_taken: usize,
    /// Darks taken.
    pub darks_taken: usize,
}

impl<'a> Timeline<'a> {
    /// A timeline at home, at time 0, with no references yet.
    pub fn new(cfg: &'a SweepConfig) -> Timeline<'a> {
        Timeline::on(Clock::new(cfg))
    }

    /// [`Timeline::new`] on `clock`.
    pub fn on(clock: Clock<'a>) -> Timeline<'a> {
        Timeline {
            clock,
            t: 0.0,
            at: HOME,
            whites: HashMap::new(),
            dark: None,
            fetch_s: 0.0,
            whites_taken: 0,
            darks_taken: 0,
        }
    }

    fn go(&mut self, to: [f64; 4]) {
        self.t += self.clock.travel_s(&self.at, &to);
        self.at = to;
    }

    /// A scan and its exchanges on the link.
    fn scan(&mut self) {
        self.t += self.clock.scan_s + self.clock.wire_s();
        self.fetch_s = 0.0;
    }

    fn take_white(&mut self, inc: f64) {
        self.scan();
        self.whites.insert(white_key(inc), self.t);
        self.whites_taken += 1;
    }

    /// Measures `points` in order, with their references as the plan's schedule takes them.
    pub fn measure(&mut self, points: &[Point]) {
        let passes = self.clock.cfg.references.schedule == ReferenceSchedule::Passes;
        for run in runs(points) {
            if passes {
                // The runner waits for the pass before moving to the run, as it may go to a white first.
                self.fetch_s = 0.0;
                self.pass(run);
            }
            for p in run {
                self.point(p);
            }
        }
    }

    /// Parks the instrument at home, as a sweep ends.
    pub fn park(&mut self) {
        self.go(HOME);
    }

    fn pass(&mut self, run: &[Point]) {
        let whites = &self.whites;
        let due = whites_due(&self.clock, self.at, run, self.t, |k| whites.get(&k).copied());
        let orientation = run[0].orientation;
        for inc in due {
            self.go(self.clock.white_pose(inc, orientation));
            self.dark_if_stale();
            self.take_white(inc);
        }
    }

    fn point(&mut self, p: &Point) {
        let recheck = self.clock.cfg.references.white_recheck_s;
        if self
            .whites
            .get(&white_key(p.inc))
            .is_none_or(|w| !fresh(*w, self.t, recheck))
        {
            self.go(self.clock.white_pose(p.inc, p.orientation));
            self.dark_if_stale();
            self.take_white(p.inc);
        }
        // The last point's fetch, overlapped with this move where it needs no detour.
        if self.fetch_s > 0.0 && self.clock.route(&self.at, &p.pose()).is_empty() {
            self.t -= self.fetch_s.min(self.clock.travel_s(&self.at, &p.pose()));
        }
        self.go(p.pose());
        self.dark_if_stale();
        self.scan();
        if self.clock.cfg.pipeline.fetch_during_move {
            self.fetch_s = OVERLAPPED_BYTES * self.clock.byte_s;
        }
    }

    fn dark_if_stale(&mut self) {
        if self
            .dark
            .is_none_or(|d| self.t - d > self.clock.cfg.references.dark_max_age_s)
        {
            self.scan();
            self.dark = Some(self.t);
            self.darks_taken += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(orientation: f64, inc: f64, rcv: f64) -> Point {
        Point { orientation, inc, rcv }
    }

    #[test]
    fn a_run_gets_the_whites_it_lacks_nearest_incidence_first() {
        let cfg = SweepConfig::default();
        let clock = Clock::new(&cfg);
        let run = [point(0.0, 0.0, 20.0), point(0.0, 30.0, 20.0), point(0.0, 60.0, 20.0)];
        let none = |_| None;
        assert_eq!(whites_due(&clock, HOME, &run, 0.0, none), vec![0.0, 30.0, 60.0]);
        let at_60 = [60.0, 0.0, 0.0, 0.0];
        assert_eq!(whites_due(&clock, at_60, &run, 0.0, none), vec![60.0, 30.0, 0.0]);
        // A fresh white is kept; one that would expire during the run is not.
        let recheck = cfg.references.white_recheck_s;
        let taken = |k| (k == white_key(30.0)).then_some(100.0 - recheck + AGE_MARGIN_S / 2.0);
        assert_eq!(whites_due(&clock, HOME, &run, 100.0, taken), vec![0.0, 30.0, 60.0]);
        let taken = |k| (k == white_key(30.0)).then_some(100.0);
        assert_eq!(whites_due(&clock, HOME, &run, 100.0, taken), vec![0.0, 60.0]);
    }

    #[test]
    fn a_clock_going_straight_moves_past_the_source_as_a_rig_whose_arms_pass_does() {
        let cfg = SweepConfig::default();
        let (round, straight) = (Clock::new(&cfg), Clock::new(&cfg).going_straight(true));
        // From the source's side to the specular side at 30°: the detector crosses the source.
        let (a, b) = ([30.0, -50.0, 0.0, 0.0], [30.0, 20.0, 0.0, 0.0]);
        assert!(!round.route(&a, &b).is_empty());
        assert!(straight.route(&a, &b).is_empty());
        assert_eq!(straight.travel_s(&a, &b), move_time(&cfg.timing, &a, &b));
        assert!(round.travel_s(&a, &b) > straight.travel_s(&a, &b) + 0.5);
        // The timeline of such points (a white pass, then across the source and back) follows it.
        let run = [point(0.0, 30.0, -50.0), point(0.0, 30.0, 20.0), point(0.0, 30.0, -40.0)];
        let (mut tr, mut ts) = (Timeline::on(round), Timeline::on(straight));
        tr.measure(&run);
        ts.measure(&run);
        assert!(tr.t > ts.t + 1.0, "{} {}", tr.t, ts.t);
        // Clear of the source, both move alike.
        let c = [30.0, 40.0, 0.0, 0.0];
        assert_eq!(round.travel_s(&b, &c), straight.travel_s(&b, &c));
    }

    #[test]
    fn an_incidence_too_far_ahead_waits_for_its_point() {
        let mut cfg = SweepConfig::default();
        cfg.references.white_recheck_s = 90.0;
        let clock = Clock::new(&cfg);
        // 60 points at 0° (over 30 s), then one at 45°: its white, taken now, would be too near its age by then.
        let mut run: Vec<Point> = (0..60).map(|k| point(0.0, 0.0, 10.0 + f64::from(k))).collect();
        run.push(point(0.0, 45.0, 20.0));
        assert_eq!(whites_due(&clock, HOME, &run, 0.0, |_| None), vec![0.0]);
    }

    #[test]
    fn passes_take_fewer_seconds_than_whites_on_demand_on_the_default_grid() {
        let cfg = SweepConfig::default();
        let points: Vec<Point> = cfg.plan().unwrap().steps.iter().map(|s| s.point).collect();
        let mut passes = Timeline::new(&cfg);
        passes.measure(&points);
        let mut old = cfg.clone();
        old.references.schedule = ReferenceSchedule::OnDemand;
        let mut on_demand = Timeline::new(&old);
        on_demand.measure(&points);
        assert!(passes.t < on_demand.t, "{} vs {}", passes.t, on_demand.t);
        // On demand: one white per incidence, kept through the three orientations, and one dark.
        assert_eq!((on_demand.whites_taken, on_demand.darks_taken), (5, 1));
        assert_eq!(passes.darks_taken, 1);
    }
}
