//! The sweep plan (`config/sweep.toml`): which geometries, in which order, and how long.
//!
//! Pure: validates the configuration, drops occluded points (and says so),
//! orders the rest to cut motion time — orientations outermost, incidences
//! ascending, viewing angles serpentine (unless the plain ascending order is
//! shorter, as on a one-view grid) — routes each move that would pass
//! the source round it with the tilt raised, and estimates instrument time
//! with the same trapezoidal motion model the instrument uses.

use std::collections::BTreeSet;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::references::{ReferenceSchedule, Timeline};
use crate::color::Colorimetry;
use crate::domain::{AGE_S, DURATION_MS, Interval, OCCLUSION_MIN_DEG, OutOfDomain, Validate, check_axis_dynamics};
use crate::units::{Trapezoid, closest_approach, phase_angle};

/// A set of angles: an explicit list or an inclusive range.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AngleSet {
    /// Explicit values, degrees.
    List(Vec<f64>),
    /// `start`, `start + step`, … up to and including `stop`.
    Range {
        /// First angle.
        start: f64,
        /// Last angle (included when on the grid).
        stop: f64,
        /// Spacing, > 0.
        step: f64,
    },
}

/// Read through an untagged mirror, whose own error ("did not match any
/// variant of untagged enum") names a Rust type instead of what to write.
impl<'de> Deserialize<'de> for AngleSet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            List(Vec<f64>),
            Range { start: f64, stop: f64, step: f64 },
        }
        match Form::deserialize(d) {
            Ok(Form::List(v)) => Ok(AngleSet::List(v)),
            Ok(Form::Range { start, stop, step }) => Ok(AngleSet::Range { start, stop, step }),
            Err(_) => Err(serde::de::Error::custom(
                "expected a list of angles in degrees, e.g. [0, 15, 30], or a range { start = -80, stop = 80, step = 2 }",
            )),
        }
    }
}

impl std::fmt::Display for AngleSet {
    /// `0, 45, 90` for a list, `-80 to 80 step 2` for a range.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AngleSet::List(v) => {
                let parts: Vec<String> = v.iter().map(|a| format!("{a}")).collect();
                write!(f, "{}", parts.join(", "))
            }
            AngleSet::Range { start, stop, step } => write!(f, "{start} to {stop} step {step}"),
        }
    }
}

impl AngleSet {
    /// How many angles there are, from a range's ends and step alone (nothing is
    /// listed), after checking each number given against `domain`.
    fn count(&self, key: &str, domain: Interval) -> Result<f64, OutOfDomain> {
        match self {
            AngleSet::List(v) if v.is_empty() => Err(OutOfDomain::new(key, "no angles given")),
            AngleSet::List(v) => domain.check_all(key, v).map(|()| v.len() as f64),
            AngleSet::Range { start, stop, step } => {
                domain.check(&format!("{key}.start"), *start)?;
                domain.check(&format!("{key}.stop"), *stop)?;
                Interval::above(0.0, 360.0).check(&format!("{key}.step"), *step)?;
                Ok(((stop - start).abs() / step + 1e-9).floor() + 1.0)
            }
        }
    }

    /// The angles, in the order given (ranges ascending or descending); only
    /// called once [`AngleSet::count`] has bounded how many there are.
    fn values(&self) -> Vec<f64> {
        match self {
            AngleSet::List(v) => v.clone(),
            AngleSet::Range { start, stop, step } => {
                let n = ((stop - start).abs() / step + 1e-9).floor() as usize;
                let dir = if stop >= start { 1.0 } else { -1.0 };
                (0..=n).map(|i| start + dir * step * i as f64).collect()
            }
        }
    }
}

/// Refuses two angles of `values` that name the same point: closer than
/// [`SAME_ANGLE_DEG`], or, with a `period` (360° for orientations), equal modulo it.
/// Refused rather than merged, so the file says exactly what is measured.
fn refuse_repeats(key: &str, values: &[f64], period: Option<f64>) -> Result<(), OutOfDomain> {
    let wrap = |v: f64| period.map_or(v, |p| v.rem_euclid(p));
    let gap = |a: f64, b: f64| {
        let d = (wrap(b) - wrap(a)).abs();
        period.map_or(d, |p| d.min(p - d))
    };
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| wrap(*a).total_cmp(&wrap(*b)));
    let mut neighbours: Vec<(f64, f64)> = sorted.windows(2).map(|w| (w[0], w[1])).collect();
    if let (Some(_), Some(first), Some(last)) = (period, sorted.first(), sorted.last()) {
        neighbours.push((*last, *first));
    }
    match neighbours
        .into_iter()
        .find(|(a, b)| sorted.len() > 1 && gap(*a, *b) < SAME_ANGLE_DEG)
    {
        None => Ok(()),
        Some((a, b)) => Err(OutOfDomain::new(
            key,
            match period {
                Some(p) => format!("{a}° and {b}° are the same orientation (taken modulo {p}°); give each once"),
                None => format!("{a}° and {b}° are the same angle (within {SAME_ANGLE_DEG}°); give each once"),
            },
        )),
    }
}

/// What the sample is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SampleGiven")]
pub struct SampleInfo {
    /// Short name.
    pub name: String,
    /// Free description (material, weave, colour, preparation).
    pub description: String,
}

impl Default for SampleInfo {
    fn default() -> Self {
        SampleInfo {
            name: "silk".into(),
            description: "plain-weave silk; orientation 0° = warp along the plane of incidence".into(),
        }
    }
}

impl SampleInfo {
    /// `name — description`, or the name alone when there is no description.
    pub fn label(&self) -> String {
        if self.description.is_empty() {
            self.name.clone()
        } else {
            format!("{} — {}", self.name, self.description)
        }
    }
}

/// `[sample]` as written: the default description is the default sample's, so
/// it is kept only for that sample (another `name` alone has no description).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SampleGiven {
    name: Option<String>,
    description: Option<String>,
}

impl From<SampleGiven> for SampleInfo {
    fn from(g: SampleGiven) -> Self {
        let d = SampleInfo::default();
        match (g.name, g.description) {
            (Some(name), None) if name != d.name => SampleInfo {
                name,
                description: String::new(),
            },
            (name, description) => SampleInfo {
                name: name.unwrap_or(d.name),
                description: description.unwrap_or(d.description),
            },
        }
    }
}

/// The geometry grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryPlan {
    /// Incidence angles θi, degrees (0–85).
    pub incidence_deg: AngleSet,
    /// Signed viewing angles θv, degrees (−85…85, positive on the specular side).
    pub view_deg: AngleSet,
    /// Sample orientations ψ to the warp, degrees.
    pub orientation_deg: AngleSet,
    /// The instrument's closest source–detector approach, degrees.
    pub occlusion_min_deg: f64,
    /// Extra clearance the plan keeps beyond it, degrees.
    pub occlusion_margin_deg: f64,
    /// Tilt used to go round the source when a move must pass it, degrees.
    pub detour_tilt_deg: f64,
}

impl Default for GeometryPlan {
    fn default() -> Self {
        GeometryPlan {
            incidence_deg: AngleSet::List(vec![0.0, 15.0, 30.0, 45.0, 60.0]),
            view_deg: AngleSet::Range {
                start: -80.0,
                stop: 80.0,
                step: 2.0,
            },
            orientation_deg: AngleSet::List(vec![0.0, 45.0, 90.0]),
            occlusion_min_deg: 5.0,
            occlusion_margin_deg: 0.0,
            detour_tilt_deg: 8.0,
        }
    }
}

/// How integration time is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExposureMode {
    /// Always `int_ms` at `range`.
    Fixed,
    /// Start at `int_ms`; on saturation shorten (down to `min_int_ms`), then lower the gain range.
    Auto,
}

/// Exposure policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExposurePlan {
    /// Fixed or auto-ranging.
    pub mode: ExposureMode,
    /// Integration time, ms.
    pub int_ms: u32,
    /// Exposures averaged per scan.
    pub avg: u32,
    /// Gain range to start with (0 ×1, 1 ×1/10, 2 ×1/100).
    pub range: u8,
    /// Shortest integration auto-ranging may use, ms.
    pub min_int_ms: u32,
}

impl Default for ExposurePlan {
    fn default() -> Self {
        ExposurePlan {
            mode: ExposureMode::Auto,
            int_ms: 100,
            avg: 2,
            range: 0,
            min_int_ms: 10,
        }
    }
}

/// What to do while the lamp warms up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WarmupPolicy {
    /// Wait until the lamp reports READY.
    Wait,
    /// Start at once; points measured while warming are flagged WARMUP.
    Warn,
}

/// Dark and white reference policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferencePlan {
    /// Lamp warm-up policy.
    pub warmup: WarmupPolicy,
    /// Longest to wait for the warm-up, s.
    pub warmup_max_s: f64,
    /// A dark older than this (instrument seconds) is taken again.
    pub dark_max_age_s: f64,
    /// Re-measure the white at the current incidence when it is older than this, s.
    pub white_recheck_s: f64,
    /// Viewing angle at which whites are measured (moved off the source if occluded), degrees.
    pub white_view_deg: f64,
    /// When whites are taken: `passes` (the whites each run of one
    /// orientation needs, together before it) or `on-demand` (each when a
    /// point first needs it, as sessions recorded before this setting were
    /// measured). Darks are taken when a scan first needs one.
    pub schedule: ReferenceSchedule,
}

impl Default for ReferencePlan {
    fn default() -> Self {
        ReferencePlan {
            warmup: WarmupPolicy::Wait,
            warmup_max_s: 3600.0,
            dark_max_age_s: 1800.0,
            white_recheck_s: 900.0,
            white_view_deg: 0.0,
            schedule: ReferenceSchedule::Passes,
        }
    }
}

/// Nominal instrument timing, for the estimate only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingModel {
    /// Arm top speed, °/s.
    pub arm_speed_dps: f64,
    /// Arm acceleration, °/s².
    pub arm_accel_dps2: f64,
    /// Rotation top speed, °/s.
    pub rot_speed_dps: f64,
    /// Rotation acceleration, °/s².
    pub rot_accel_dps2: f64,
    /// Arm settle, ms.
    pub arm_settle_ms: f64,
    /// Rotation settle, ms.
    pub rot_settle_ms: f64,
    /// Spectrometer readout per exposure, ms.
    pub readout_ms: f64,
    /// Baud rate of the instrument's serial link, for the time its exchanges
    /// take on the wire (0: an ideal link, as the built-in simulator's by default).
    pub link_baud: u32,
}

impl Default for TimingModel {
    fn default() -> Self {
        use crate::units::nominal as n;
        TimingModel {
            arm_speed_dps: n::ARM_SPEED_DPS,
            arm_accel_dps2: n::ARM_ACCEL_DPS2,
            rot_speed_dps: n::ROT_SPEED_DPS,
            rot_accel_dps2: n::ROT_ACCEL_DPS2,
            arm_settle_ms: n::ARM_SETTLE_MS,
            rot_settle_ms: n::ROT_SETTLE_MS,
            readout_ms: n::READOUT_MS,
            link_baud: 0,
        }
    }
}

/// How the steps of consecutive points overlap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelinePlan {
    /// Once a point's exposure is over (and unsaturated), start the move to
    /// the next point and fetch the spectrum while the axes travel, where the
    /// next point needs no white first and no detour round the source. A
    /// session recorded before this setting existed reads as `false`, as it
    /// was measured.
    pub fetch_during_move: bool,
    /// Whether `fetch_during_move` applies on a rig of separate controllers
    /// too, where the detector can keep a spectrum to send later (the PR-655:
    /// `M0`, then `D5`, while the stages move). An Ocean spectrometer sends its
    /// spectrum as it takes it, so a rig with one measures and moves in turn
    /// either way. A session recorded before this setting existed reads as
    /// `false`, as it was measured.
    pub rigs: bool,
}

impl Default for PipelinePlan {
    fn default() -> Self {
        PipelinePlan {
            fetch_during_move: true,
            rigs: true,
        }
    }
}

/// Where the session goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputPlan {
    /// Directory under which each session gets its own directory.
    pub dir: PathBuf,
}

impl Default for OutputPlan {
    fn default() -> Self {
        OutputPlan { dir: "sessions".into() }
    }
}

/// The whole sweep configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepConfig {
    /// The sample.
    pub sample: SampleInfo,
    /// The grid.
    pub geometry: GeometryPlan,
    /// Exposure.
    pub exposure: ExposurePlan,
    /// References.
    pub references: ReferencePlan,
    /// Colour values reported.
    pub colorimetry: Colorimetry,
    /// Calibration of the white standard: β_w(λ; θi, θv).
    pub white: crate::brdf::PtfeWhite,
    /// Timing for the estimate.
    pub timing: TimingModel,
    /// Overlap of consecutive points' steps.
    pub pipeline: PipelinePlan,
    /// Output.
    pub output: OutputPlan,
    /// Adaptive sweeps: off unless enabled.
    pub adaptive: super::adaptive::AdaptiveConfig,
}

/// A plan that cannot be carried out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A value is out of its domain or inconsistent with another.
    #[error("{0}")]
    Invalid(#[from] OutOfDomain),
    /// Every point is occluded.
    #[error("nothing to measure: all {0} points of the grid are too close to the source")]
    AllOccluded(usize),
}

/// Angles this close count as equal (floating-point noise in the trigonometry).
pub const ANGLE_EPS: f64 = 1e-6;

/// Angles of one set closer than this are the same point: the resolution of [`Point::key`].
pub const SAME_ANGLE_DEG: f64 = 1e-3;

/// Most grid points a plan may hold, occluded ones included. The default plan has
/// 1 215; 100 000 are some two days of instrument time at its pace. The count is
/// worked out from the lists' lengths and the ranges' ends and steps before any
/// angle is listed, so a mistyped step (1e-7) is refused rather than allocated.
pub const MAX_PLAN_POINTS: f64 = 100_000.0;

/// Sample orientations ψ, degrees: one turn either way (ψ is taken modulo 360°).
pub const ORIENTATION_DEG: Interval = Interval::closed(-360.0, 360.0);

/// Travel of the incidence arm, degrees.
pub const INC_TRAVEL: (f64, f64) = (0.0, 85.0);
/// Travel of the receiver arm, degrees.
pub const RCV_TRAVEL: (f64, f64) = (-85.0, 85.0);

/// Where to start: points already measured and the numbering to continue.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Keys ([`Point::key`]) of points already in the session.
    pub done: BTreeSet<(i64, i64, i64)>,
    /// Next row number.
    pub next_seq: u64,
    /// Next reference id.
    pub next_ref: u64,
    /// The rows already in the session, as an adaptive sweep's choices need them.
    pub observed: Vec<super::adaptive::Observation>,
}

/// One geometry to measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Sample orientation ψ, degrees.
    pub orientation: f64,
    /// Incidence θi, degrees.
    pub inc: f64,
    /// Signed view θv, degrees.
    pub rcv: f64,
}

impl Point {
    /// The instrument pose of this point (tilt 0).
    pub fn pose(&self) -> [f64; 4] {
        [self.inc, self.rcv, 0.0, self.orientation]
    }

    /// A key that identifies the point to 1 mdeg, for resuming.
    pub fn key(&self) -> (i64, i64, i64) {
        let m = |v: f64| (v * 1000.0).round() as i64;
        (m(self.orientation), m(self.inc), m(self.rcv))
    }
}

/// A point and the poses to pass through on the way to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The point.
    pub point: Point,
    /// Waypoints before it (a detour round the source), in order.
    pub via: Vec<[f64; 4]>,
}

/// A point the plan leaves out, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Skipped {
    /// The point.
    pub point: Point,
    /// Source–detector separation, degrees.
    pub phase_deg: f64,
}

/// The plan: ordered steps, what was skipped, and estimates.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// What to measure, in order.
    pub steps: Vec<Step>,
    /// Occluded points left out.
    pub skipped: Vec<Skipped>,
    /// Incidences in the plan.
    pub incidences: Vec<f64>,
    /// Orientations in the plan (outer loop order).
    pub orientations: Vec<f64>,
    /// Estimated motion time of this order, s.
    pub motion_s: f64,
    /// Estimated motion time of the naive order (views always ascending), s.
    pub naive_motion_s: f64,
    /// Estimated total instrument time after the warm-up (motion, exposures,
    /// references, the link, and the park at the end), s.
    pub total_s: f64,
    /// Whites and darks the estimate takes, by the reference schedule.
    pub references: (usize, usize),
}

/// Seconds to move from pose `a` to pose `b` under `t` (arms synchronised; rotation alongside).
pub fn move_time(t: &TimingModel, a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let arm_d = (0..3).map(|i| (b[i] - a[i]).abs()).fold(0.0, f64::max);
    let mut dr = (b[3] - a[3]).rem_euclid(360.0);
    if dr > 180.0 {
        dr = 360.0 - dr;
    }
    let arm = Trapezoid::new(arm_d, t.arm_speed_dps, t.arm_accel_dps2).t
        + if arm_d > 0.0 { t.arm_settle_ms / 1000.0 } else { 0.0 };
    let rot =
        Trapezoid::new(dr, t.rot_speed_dps, t.rot_accel_dps2).t + if dr > 0.0 { t.rot_settle_ms / 1000.0 } else { 0.0 };
    arm.max(rot)
}

/// Waypoints that take the detector from `a` to `b` without passing the
/// source closer than `clear` degrees: none if the straight path is clear,
/// otherwise up with the tilt, across, and down.
pub fn route(a: &[f64; 4], b: &[f64; 4], clear: f64, tilt: f64) -> Vec<[f64; 4]> {
    if closest_approach(a, b) >= clear - ANGLE_EPS {
        return vec![];
    }
    let up_a = [a[0], a[1], tilt, a[3]];
    let up_b = [b[0], b[1], tilt, b[3]];
    vec![up_a, up_b]
}

fn order_motion(t: &TimingModel, start: [f64; 4], steps: &[Step]) -> f64 {
    let mut at = start;
    let mut total = 0.0;
    for s in steps {
        for w in &s.via {
            total += move_time(t, &at, w);
            at = *w;
        }
        total += move_time(t, &at, &s.point.pose());
        at = s.point.pose();
    }
    total
}

fn build_steps(start: [f64; 4], points: &[Point], clear: f64, tilt: f64) -> Vec<Step> {
    let mut at = start;
    points
        .iter()
        .map(|p| {
            let via = route(&at, &p.pose(), clear, tilt);
            at = p.pose();
            Step { point: *p, via }
        })
        .collect()
}

/// Where the instrument is after homing.
pub const HOME: [f64; 4] = [0.0, 30.0, 0.0, 0.0];

impl SweepConfig {
    /// Checks the configuration and plans the sweep.
    pub fn plan(&self) -> Result<Plan, PlanError> {
        self.validate()?;
        let g = &self.geometry;
        let incs = g.incidence_deg.values();
        let views = g.view_deg.values();
        let orients: Vec<f64> = g
            .orientation_deg
            .values()
            .into_iter()
            .map(|o| o.rem_euclid(360.0))
            .collect();
        let clear = g.occlusion_min_deg + g.occlusion_margin_deg;
        let mut incs_sorted = incs.clone();
        incs_sorted.sort_by(f64::total_cmp);
        let mut views_sorted = views.clone();
        views_sorted.sort_by(f64::total_cmp);
        let mut skipped = Vec::new();
        let mut planned = Vec::new();
        let mut naive = Vec::new();
        for &orientation in &orients {
            for (k, &inc) in incs_sorted.iter().enumerate() {
                let keep = |rcv: &f64| phase_angle(inc, *rcv, 0.0) >= clear - ANGLE_EPS;
                for &rcv in &views_sorted {
                    let p = Point { orientation, inc, rcv };
                    if keep(&rcv) {
                        naive.push(p);
                    } else {
                        skipped.push(Skipped {
                            point: p,
                            phase_deg: phase_angle(inc, rcv, 0.0),
                        });
                    }
                }
                // Serpentine: every other incidence walks the views backwards.
                let row: Vec<Point> = views_sorted
                    .iter()
                    .filter(|r| keep(r))
                    .map(|&rcv| Point { orientation, inc, rcv })
                    .collect();
                if k % 2 == 0 {
                    planned.extend(row);
                } else {
                    planned.extend(row.into_iter().rev());
                }
            }
        }
        if planned.is_empty() {
            return Err(PlanError::AllOccluded(skipped.len()));
        }
        let serpentine = build_steps(HOME, &planned, clear, g.detour_tilt_deg);
        let naive_steps = build_steps(HOME, &naive, clear, g.detour_tilt_deg);
        let serpentine_s = order_motion(&self.timing, HOME, &serpentine);
        let naive_motion_s = order_motion(&self.timing, HOME, &naive_steps);
        // Serpentine nearly always wins; on odd grids (one view, say) the plain order can be shorter.
        let (steps, motion_s) = if serpentine_s <= naive_motion_s {
            (serpentine, serpentine_s)
        } else {
            (naive_steps, naive_motion_s)
        };
        let mut timeline = Timeline::new(self);
        timeline.measure(&steps.iter().map(|s| s.point).collect::<Vec<_>>());
        timeline.park();
        let total_s = timeline.t;
        Ok(Plan {
            steps,
            skipped,
            incidences: incs_sorted,
            orientations: orients,
            motion_s,
            naive_motion_s,
            total_s,
            references: (timeline.whites_taken, timeline.darks_taken),
        })
    }
}

impl SweepConfig {
    /// Seconds one scan takes at the configured exposure: its averages, each an
    /// integration and a readout.
    pub fn scan_s(&self) -> f64 {
        let e = &self.exposure;
        f64::from(e.avg) * (f64::from(e.int_ms) + self.timing.readout_ms) / 1000.0
    }
}

impl Validate for SweepConfig {
    /// Every value against its domain: angles within the instrument's travel and
    /// given once, at most [`MAX_PLAN_POINTS`] grid points, clearances the
    /// instrument can keep, exposures it can make, positive times and speeds.
    fn validate(&self) -> Result<(), OutOfDomain> {
        let g = &self.geometry;
        let travel = |(lo, hi): (f64, f64)| Interval::closed(lo, hi);
        let sets = [
            (
                "geometry.incidence_deg",
                &g.incidence_deg,
                travel(INC_TRAVEL),
                None,
                "incidences",
            ),
            ("geometry.view_deg", &g.view_deg, travel(RCV_TRAVEL), None, "views"),
            (
                "geometry.orientation_deg",
                &g.orientation_deg,
                ORIENTATION_DEG,
                Some(360.0),
                "orientations",
            ),
        ];
        let mut counts = Vec::new();
        for (key, set, domain, _, _) in &sets {
            counts.push(set.count(key, *domain)?);
        }
        let points: f64 = counts.iter().product();
        if points > MAX_PLAN_POINTS {
            let largest = (0..sets.len()).fold(0, |m, k| if counts[k] > counts[m] { k } else { m });
            let sizes: Vec<String> = sets.iter().zip(&counts).map(|(s, n)| format!("{n} {}", s.4)).collect();
            return Err(OutOfDomain::new(
                sets[largest].0,
                format!(
                    "the grid would hold {points} points ({}); a plan holds at most {MAX_PLAN_POINTS}",
                    sizes.join(" × ")
                ),
            ));
        }
        for (key, set, domain, period, _) in &sets {
            let values = set.values();
            // A range's ends are in the domain; its last step may still overshoot by rounding.
            domain.check_all(key, &values)?;
            refuse_repeats(key, &values, *period)?;
        }
        OCCLUSION_MIN_DEG.check("geometry.occlusion_min_deg", g.occlusion_min_deg)?;
        Interval::closed(0.0, 20.0).check("geometry.occlusion_margin_deg", g.occlusion_margin_deg)?;
        let clear = g.occlusion_min_deg + g.occlusion_margin_deg;
        Interval::closed(clear + 0.5, 60.0)
            .check("geometry.detour_tilt_deg", g.detour_tilt_deg)
            .map_err(|e| OutOfDomain::new(e.key, format!("{}: it must clear the source ({clear}°)", e.reason)))?;
        let e = &self.exposure;
        Interval::closed(3.0, 30_000.0).check("exposure.int_ms", f64::from(e.int_ms))?;
        Interval::closed(1.0, 100.0).check("exposure.avg", f64::from(e.avg))?;
        Interval::closed(0.0, 2.0).check("exposure.range", f64::from(e.range))?;
        Interval::closed(3.0, f64::from(e.int_ms)).check("exposure.min_int_ms", f64::from(e.min_int_ms))?;
        let r = &self.references;
        AGE_S.check("references.warmup_max_s", r.warmup_max_s)?;
        AGE_S.check("references.dark_max_age_s", r.dark_max_age_s)?;
        AGE_S.check("references.white_recheck_s", r.white_recheck_s)?;
        travel(RCV_TRAVEL).check("references.white_view_deg", r.white_view_deg)?;
        // A radiance factor: a little above 1 is possible for PTFE, a percentage (99) is not.
        let beta = Interval::above(0.0, 1.2);
        beta.check("white.beta_380", self.white.beta_380)?;
        beta.check("white.beta_780", self.white.beta_780)?;
        Interval::PROBABILITY.check("white.angular", self.white.angular)?;
        let t = &self.timing;
        check_axis_dynamics(
            "timing",
            [
                t.arm_speed_dps,
                t.arm_accel_dps2,
                t.rot_speed_dps,
                t.rot_accel_dps2,
                t.arm_settle_ms,
                t.rot_settle_ms,
            ],
        )?;
        DURATION_MS.check("timing.readout_ms", t.readout_ms)?;
        if t.link_baud != 0 {
            Interval::closed(9600.0, 115_200.0).check("timing.link_baud", f64::from(t.link_baud))?;
        }
        self.adaptive.validate()?;
        Ok(())
    }
}

impl Plan {
    /// Points planned at orientation `o`.
    pub fn count_at(&self, o: f64) -> usize {
        self.steps.iter().filter(|s| s.point.orientation == o).count()
    }

    /// Keeps only the points on the specular side of the source (θv > −θi),
    /// for an instrument whose detector arm can neither pass the source arm
    /// nor lift over it: every move between such points keeps the arms in
    /// their order, so none needs a detour. Returns how many were left out.
    pub fn near_side_only(&mut self) -> usize {
        let before = self.steps.len();
        self.steps.retain(|s| s.point.rcv > -s.point.inc);
        for s in &mut self.steps {
            s.via.clear();
        }
        before - self.steps.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_side_only_keeps_the_specular_side_of_the_source_without_detours() {
        let mut plan = SweepConfig::default().plan().unwrap();
        let before = plan.steps.len();
        let far = plan.steps.iter().filter(|s| s.point.rcv < -s.point.inc).count();
        assert!(far > 0 && plan.steps.iter().any(|s| !s.via.is_empty()));
        assert_eq!(plan.near_side_only(), far);
        assert_eq!(plan.steps.len(), before - far);
        assert!(
            plan.steps
                .iter()
                .all(|s| s.via.is_empty() && s.point.rcv > -s.point.inc)
        );
        // Consecutive points never cross the source.
        for w in plan.steps.windows(2) {
            let (a, b) = (w[0].point, w[1].point);
            assert!(a.rcv + a.inc > 0.0 && b.rcv + b.inc > 0.0);
        }
    }

    #[test]
    fn the_default_plan_is_the_seed_grid_without_the_occluded_points() {
        let plan = SweepConfig::default().plan().unwrap();
        // 5 incidences × 81 views × 3 orientations, less those within 5° of the source.
        let occluded_per_orientation = [0.0f64, 15.0, 30.0, 45.0, 60.0]
            .iter()
            .map(|i| {
                (-80..=80)
                    .step_by(2)
                    .filter(|v| (i + f64::from(*v)).abs() < 5.0)
                    .count()
            })
            .sum::<usize>();
        assert_eq!(plan.skipped.len(), 3 * occluded_per_orientation);
        assert_eq!(plan.steps.len(), 3 * (5 * 81 - occluded_per_orientation));
        assert!(plan.skipped.iter().any(|s| s.point.inc == 0.0 && s.point.rcv == 0.0));
        assert!(plan.motion_s < plan.naive_motion_s);
    }

    #[test]
    fn the_estimate_counts_the_link_and_what_fetching_during_moves_hides() {
        use crate::sweep::references::{OVERLAPPED_BYTES, POINT_BYTES};
        // Whites good for the whole sweep, so both orders take the same references.
        let mut c = SweepConfig::default();
        c.references.white_recheck_s = 86_400.0;
        let ideal = c.plan().unwrap();
        c.timing.link_baud = 38_400;
        c.pipeline.fetch_during_move = false;
        let plain = c.plan().unwrap();
        let byte_s = 10.0 / 38_400.0;
        // Every scan, the references' too, crosses the link.
        let (whites, darks) = plain.references;
        let want = ideal.total_s + (plain.steps.len() + whites + darks) as f64 * POINT_BYTES * byte_s;
        assert!((plain.total_s - want).abs() < 1e-6, "{} vs {want}", plain.total_s);
        c.pipeline.fetch_during_move = true;
        let overlapped = c.plan().unwrap();
        let hidden = plain.total_s - overlapped.total_s;
        // Every point but those after a detour or a white (and the first) hides its fetch.
        let detours = plain.steps[1..].iter().filter(|s| !s.via.is_empty()).count();
        let most = (plain.steps.len() - 1 - detours) as f64 * OVERLAPPED_BYTES * byte_s;
        assert!(hidden > 0.9 * most && hidden <= most + 1e-6, "{hidden} of {most}");
    }

    #[test]
    fn every_move_that_would_pass_the_source_goes_round_it() {
        let plan = SweepConfig::default().plan().unwrap();
        let mut at = HOME;
        for s in &plan.steps {
            for w in s.via.iter().chain(std::iter::once(&s.point.pose())) {
                assert!(closest_approach(&at, w) >= 5.0 - ANGLE_EPS, "{at:?} → {w:?}");
                at = *w;
            }
        }
    }

    #[test]
    fn angles_outside_the_travel_are_an_error_naming_the_key() {
        let mut c = SweepConfig::default();
        c.geometry.incidence_deg = AngleSet::List(vec![30.0, 90.0]);
        let e = c.plan().unwrap_err();
        assert!(
            e.to_string().contains("geometry.incidence_deg") && e.to_string().contains("90"),
            "{e}"
        );
    }

    #[test]
    fn an_occluded_only_plan_is_an_error() {
        let mut c = SweepConfig::default();
        c.geometry.incidence_deg = AngleSet::List(vec![10.0]);
        c.geometry.view_deg = AngleSet::List(vec![-10.0, -8.0]);
        assert_eq!(c.plan().unwrap_err(), PlanError::AllOccluded(6));
    }

    #[test]
    fn a_range_includes_its_stop_and_refuses_a_zero_step() {
        let r = AngleSet::Range {
            start: -4.0,
            stop: 4.0,
            step: 2.0,
        };
        let travel = Interval::closed(-85.0, 85.0);
        assert_eq!(r.count("k", travel), Ok(5.0));
        assert_eq!(r.values(), [-4.0, -2.0, 0.0, 2.0, 4.0]);
        for step in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let bad = AngleSet::Range {
                start: 0.0,
                stop: 4.0,
                step,
            };
            assert_eq!(bad.count("k", travel).unwrap_err().key, "k.step", "{step}");
        }
    }

    #[test]
    fn a_grid_beyond_the_point_limit_is_refused_naming_its_largest_set() {
        let mut c = SweepConfig::default();
        c.geometry.view_deg = AngleSet::Range {
            start: -80.0,
            stop: 80.0,
            step: 1e-7,
        };
        let e = c.plan().unwrap_err().to_string();
        assert!(e.starts_with("`geometry.view_deg`: the grid would hold"), "{e}");
        assert!(e.contains("5 incidences × 1600000001 views × 3 orientations"), "{e}");
        // The limit itself is allowed.
        c.geometry.view_deg = AngleSet::List((0..20).map(|v| f64::from(v) * 4.0 - 40.0).collect());
        c.geometry.incidence_deg = AngleSet::List((0..50).map(f64::from).collect());
        c.geometry.orientation_deg = AngleSet::List((0..100).map(f64::from).collect());
        assert!(c.validate().is_ok());
    }

    #[test]
    fn orientations_equal_modulo_360_and_repeated_angles_are_refused() {
        let mut c = SweepConfig::default();
        c.geometry.orientation_deg = AngleSet::List(vec![0.0, 45.0, 360.0]);
        let e = c.plan().unwrap_err().to_string();
        assert!(
            e.contains("`geometry.orientation_deg`") && e.contains("0° and 360°"),
            "{e}"
        );
        // Beyond one turn either way is outside the domain before it can alias.
        c.geometry.orientation_deg = AngleSet::List(vec![0.0, 720.0]);
        assert!(c.plan().unwrap_err().to_string().contains("[-360, 360], not 720"));
        c.geometry.orientation_deg = AngleSet::List(vec![-90.0, 0.0, 270.0]);
        assert!(c.plan().is_err());
        c.geometry.orientation_deg = AngleSet::List(vec![0.0, 359.9999]);
        assert!(c.plan().is_err());
        c = SweepConfig::default();
        c.geometry.view_deg = AngleSet::List(vec![10.0, 20.0, 10.0]);
        let e = c.plan().unwrap_err().to_string();
        assert!(e.contains("`geometry.view_deg`: 10° and 10°"), "{e}");
    }

    #[test]
    fn nan_zero_and_negative_settings_are_refused_naming_their_key() {
        type Set = fn(&mut SweepConfig);
        let cases: [(&str, Set); 6] = [
            ("geometry.detour_tilt_deg", |c| c.geometry.detour_tilt_deg = f64::NAN),
            ("geometry.occlusion_margin_deg", |c| {
                c.geometry.occlusion_margin_deg = -1.0
            }),
            ("timing.arm_speed_dps", |c| c.timing.arm_speed_dps = 0.0),
            ("timing.rot_accel_dps2", |c| c.timing.rot_accel_dps2 = f64::NAN),
            ("references.warmup_max_s", |c| c.references.warmup_max_s = -5.0),
            ("white.beta_380", |c| c.white.beta_380 = 97.5),
        ];
        for (key, set) in cases {
            let mut c = SweepConfig::default();
            set(&mut c);
            let e = c.plan().unwrap_err().to_string();
            assert!(e.starts_with(&format!("`{key}`: must be a number in")), "{e}");
        }
    }
}
