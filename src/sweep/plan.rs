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

use crate::color::Colorimetry;
use crate::units::{Trapezoid, closest_approach, phase_angle};

/// A set of angles: an explicit list or an inclusive range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The angles, in the order given (ranges ascending or descending).
    pub fn values(&self, key: &'static str) -> Result<Vec<f64>, PlanError> {
        match self {
            AngleSet::List(v) => Ok(v.clone()),
            AngleSet::Range { start, stop, step } => {
                if !step.is_finite() || *step <= 0.0 || step.is_nan() {
                    return Err(PlanError::Invalid {
                        key,
                        reason: format!("step must be a positive number, not {step}"),
                    });
                }
                let n = ((stop - start).abs() / step + 1e-9).floor() as usize;
                let dir = if stop >= start { 1.0 } else { -1.0 };
                Ok((0..=n).map(|i| start + dir * step * i as f64).collect())
            }
        }
    }
}

/// What the sample is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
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
}

impl Default for ReferencePlan {
    fn default() -> Self {
        ReferencePlan {
            warmup: WarmupPolicy::Wait,
            warmup_max_s: 3600.0,
            dark_max_age_s: 1800.0,
            white_recheck_s: 900.0,
            white_view_deg: 0.0,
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
    /// Output.
    pub output: OutputPlan,
}

/// A plan that cannot be carried out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A value is out of range or inconsistent.
    #[error("`{key}`: {reason}")]
    Invalid {
        /// The configuration key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Every point is occluded.
    #[error("nothing to measure: all {0} points of the grid are too close to the source")]
    AllOccluded(usize),
}

/// Angles this close count as equal (floating-point noise in the trigonometry).
pub const ANGLE_EPS: f64 = 1e-6;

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
    /// Estimated total instrument time (motion, exposures, references), s.
    pub total_s: f64,
}

fn check_range(key: &'static str, values: &[f64], (lo, hi): (f64, f64)) -> Result<(), PlanError> {
    if values.is_empty() {
        return Err(PlanError::Invalid {
            key,
            reason: "no angles given".into(),
        });
    }
    match values.iter().find(|v| !v.is_finite() || **v < lo || **v > hi) {
        Some(v) => Err(PlanError::Invalid {
            key,
            reason: format!("{v}° is outside the instrument's travel {lo}…{hi}°"),
        }),
        None => Ok(()),
    }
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
        let g = &self.geometry;
        let incs = g.incidence_deg.values("geometry.incidence_deg")?;
        let views = g.view_deg.values("geometry.view_deg")?;
        let orients: Vec<f64> = g
            .orientation_deg
            .values("geometry.orientation_deg")?
            .into_iter()
            .map(|o| o.rem_euclid(360.0))
            .collect();
        check_range("geometry.incidence_deg", &incs, INC_TRAVEL)?;
        check_range("geometry.view_deg", &views, RCV_TRAVEL)?;
        check_range("geometry.orientation_deg", &orients, (0.0, 360.0))?;
        if !(3.0..=10.0).contains(&g.occlusion_min_deg) {
            return Err(PlanError::Invalid {
                key: "geometry.occlusion_min_deg",
                reason: format!("{} is outside the instrument's 3…10°", g.occlusion_min_deg),
            });
        }
        let clear = g.occlusion_min_deg + g.occlusion_margin_deg.max(0.0);
        if g.detour_tilt_deg < clear + 0.5 || g.detour_tilt_deg > 60.0 {
            return Err(PlanError::Invalid {
                key: "geometry.detour_tilt_deg",
                reason: format!("must clear the source ({clear}°) and stay within 60°"),
            });
        }
        let e = &self.exposure;
        if !(3..=30_000).contains(&e.int_ms) || !(1..=100).contains(&e.avg) || e.range > 2 {
            return Err(PlanError::Invalid {
                key: "exposure",
                reason: "int_ms must be 3–30000, avg 1–100 and range 0–2".into(),
            });
        }
        if e.min_int_ms < 3 || e.min_int_ms > e.int_ms {
            return Err(PlanError::Invalid {
                key: "exposure.min_int_ms",
                reason: "must be at least 3 ms and at most int_ms".into(),
            });
        }
        let mut incs_sorted = incs.clone();
        incs_sorted.sort_by(f64::total_cmp);
        incs_sorted.dedup();
        let mut views_sorted = views.clone();
        views_sorted.sort_by(f64::total_cmp);
        views_sorted.dedup();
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
        let scan_s = f64::from(e.avg) * (f64::from(e.int_ms) + self.timing.readout_ms) / 1000.0;
        // Per orientation: a dark and a white per incidence, each with a move.
        let refs = orients.len() * (1 + incs_sorted.len());
        let total_s = motion_s + scan_s * (steps.len() + refs) as f64 + refs as f64 * 3.0;
        Ok(Plan {
            steps,
            skipped,
            incidences: incs_sorted,
            orientations: orients,
            motion_s,
            naive_motion_s,
            total_s,
        })
    }
}

impl Plan {
    /// Points planned at orientation `o`.
    pub fn count_at(&self, o: f64) -> usize {
        self.steps.iter().filter(|s| s.point.orientation == o).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!(r.values("k").unwrap(), [-4.0, -2.0, 0.0, 2.0, 4.0]);
        let bad = AngleSet::Range {
            start: 0.0,
            stop: 4.0,
            step: 0.0,
        };
        assert!(bad.values("k").is_err());
    }
}
