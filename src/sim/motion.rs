//! The goniometer's four axes: limits, homing, trapezoidal moves, settling, occlusion.
//!
//! Times are seconds on the simulator's clock. One motion job runs at a time
//! (a home, a single-axis move or a coordinated geometry move); the arms of a
//! geometry move share one normalised profile, so their path is a straight
//! line in angle space, which is what the occlusion check samples.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::config::MotionConfig;
use crate::protocol::command::{AxisState, ErrorWord};
pub use crate::units::Trapezoid;
use crate::units::{closest_approach, phase_angle};

/// Axis indices (0-based) and their wire numbers (1-based).
pub const INC: usize = 0;
/// Receiver arm.
pub const RCV: usize = 1;
/// Receiver tilt.
pub const TILT: usize = 2;
/// Sample rotation.
pub const ROT: usize = 3;

/// Slack the occlusion check allows for the controller's own positioning error, degrees.
pub const POSITION_SLACK_DEG: f64 = 0.05;

/// Where homing leaves the axes (inc, rcv, tilt, rot), degrees.
pub const HOME_POSE: [f64; 4] = [0.0, 30.0, 0.0, 0.0];

/// Travel limits (min, max) in degrees; rotation is continuous.
pub const TRAVEL: [(f64, f64); 4] = [
    (0.0, 85.0),
    (-85.0, 85.0),
    (-60.0, 60.0),
    (f64::NEG_INFINITY, f64::INFINITY),
];

/// What the running job is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    /// Homing.
    Home,
    /// A move commanded on this wire axis (0 = geometry move).
    Move(u8),
}

/// A running motion job.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// What it is.
    pub kind: JobKind,
    start: f64,
    from: [f64; 4],
    to: [f64; 4],
    arm: Trapezoid,
    rot: Trapezoid,
    move_end: f64,
    /// When the axes are settled and the job completes.
    pub done_at: f64,
    /// A limit switch trips on this (0-based) axis at this time.
    pub limit_at: Option<(f64, usize)>,
}

/// How a finished job ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobEnd {
    /// Reached its targets.
    Done(JobKind),
    /// Stopped on a limit switch of this (0-based) axis.
    Limit(JobKind, usize),
}

/// Why a move was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveError {
    /// Not homed.
    NoRef,
    /// Outside travel.
    Limit,
    /// Target or path too close to the source.
    Occluded,
    /// A job is running.
    Busy,
}

/// Per-axis settings that `set` may change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSettings {
    /// Top speed, °/s.
    pub speed: f64,
    /// Acceleration, °/s².
    pub accel: f64,
    /// Soft limits, degrees.
    pub min: f64,
    /// Soft limits, degrees.
    pub max: f64,
    /// Settle time, s.
    pub settle: f64,
}

/// The four-axis goniometer.
#[derive(Debug, Clone)]
pub struct Goniometer {
    /// Current still position of each axis (true position, including read-back error).
    pos: [f64; 4],
    homed: bool,
    /// Settings per axis.
    pub settings: [AxisSettings; 4],
    /// Closest approach of detector to source, degrees.
    pub occlusion_min: f64,
    /// The running job.
    pub job: Option<Job>,
    /// Error word per axis.
    pub errors: [u16; 4],
    readback_sigma: f64,
    seed: u64,
}

/// Rounds a time up to the controller's 1 ms tick, so events fall on the same
/// ticks as the host's actions and no sliver of idle time depends on rounding.
pub fn ceil_ms(t: f64) -> f64 {
    (t * 1000.0 - 1e-6).ceil() / 1000.0
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

impl Goniometer {
    /// A goniometer at its power-on pose, not homed.
    pub fn new(cfg: &MotionConfig, seed: u64) -> Self {
        let arm = |i: usize| AxisSettings {
            speed: cfg.arm_speed_dps,
            accel: cfg.arm_accel_dps2,
            min: TRAVEL[i].0,
            max: TRAVEL[i].1,
            settle: cfg.arm_settle_ms / 1000.0,
        };
        let rot = AxisSettings {
            speed: cfg.rot_speed_dps,
            accel: cfg.rot_accel_dps2,
            min: TRAVEL[ROT].0,
            max: TRAVEL[ROT].1,
            settle: cfg.rot_settle_ms / 1000.0,
        };
        let mut pos = cfg.power_on;
        pos[ROT] = pos[ROT].rem_euclid(360.0);
        Goniometer {
            pos,
            homed: false,
            settings: [arm(INC), arm(RCV), arm(TILT), rot],
            occlusion_min: cfg.occlusion_min_deg,
            job: None,
            errors: [0; 4],
            readback_sigma: cfg.readback_sigma_deg,
            seed,
        }
    }

    /// True once homed (and not reset since).
    pub fn homed(&self) -> bool {
        self.homed
    }

    /// Where the axes are at `now` (interpolated while moving).
    pub fn positions(&self, now: f64) -> [f64; 4] {
        match &self.job {
            None => self.pos,
            Some(job) => {
                let dt = now - job.start;
                let (fa, fr) = (job.arm.fraction(dt), job.rot.fraction(dt));
                let mut p: [f64; 4] = std::array::from_fn(|i| {
                    let f = if i == ROT { fr } else { fa };
                    job.from[i] + (job.to[i] - job.from[i]) * f
                });
                p[ROT] = p[ROT].rem_euclid(360.0);
                p
            }
        }
    }

    /// State of wire axis `axis` (0 = least ready of all).
    pub fn state(&self, axis: u8, now: f64) -> AxisState {
        if let Some(job) = &self.job {
            let moves = axis == 0
                || match job.kind {
                    JobKind::Home => true,
                    JobKind::Move(0) => {
                        let i = usize::from(axis - 1);
                        job.from[i] != job.to[i]
                    }
                    JobKind::Move(a) => a == axis,
                };
            if moves {
                return match job.kind {
                    JobKind::Home => AxisState::Homing,
                    _ if now < job.move_end => AxisState::Moving,
                    _ => AxisState::Settling,
                };
            }
        }
        if !self.homed {
            AxisState::NotRef
        } else {
            AxisState::Ready
        }
    }

    /// True while a job runs.
    pub fn busy(&self) -> bool {
        self.job.is_some()
    }

    /// The read-back error at a target: a fixed function of axis and target
    /// (encoder interpolation error), so repeating a move repeats the position.
    fn readback_error(&self, axis: usize, target: f64) -> f64 {
        let key = (target * 1000.0).round() as i64 as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(splitmix(self.seed ^ splitmix(key) ^ ((axis as u64) << 56)));
        let z: f64 = StandardNormal.sample(&mut rng);
        z * self.readback_sigma
    }

    fn start_job(&mut self, kind: JobKind, now: f64, to: [f64; 4]) -> f64 {
        let from = self.positions(now);
        let mut to = to;
        // Rotation takes the short way round.
        let mut dr = (to[ROT] - from[ROT]).rem_euclid(360.0);
        if dr > 180.0 {
            dr -= 360.0;
        }
        to[ROT] = from[ROT] + dr;
        let arm_d = (0..3).map(|i| (to[i] - from[i]).abs()).fold(0.0, f64::max);
        let s = &self.settings;
        let arm = Trapezoid::new(arm_d, s[INC].speed.min(s[RCV].speed), s[INC].accel.min(s[RCV].accel));
        let rot = Trapezoid::new(dr.abs(), s[ROT].speed, s[ROT].accel);
        let arm_settle = if arm_d > 0.0 { s[INC].settle } else { 0.0 };
        let rot_settle = if dr != 0.0 { s[ROT].settle } else { 0.0 };
        let move_end = ceil_ms(now + arm.t.max(rot.t));
        let done_at = ceil_ms((now + arm.t + arm_settle).max(now + rot.t + rot_settle));
        self.job = Some(Job {
            kind,
            start: now,
            from,
            to,
            arm,
            rot,
            move_end,
            done_at,
            limit_at: None,
        });
        done_at
    }

    /// Starts homing; completes at the returned time.
    pub fn home(&mut self, now: f64) -> Result<f64, MoveError> {
        if self.busy() {
            return Err(MoveError::Busy);
        }
        self.errors = [0; 4];
        Ok(self.start_job(JobKind::Home, now, HOME_POSE))
    }

    fn check_target(&self, target: &[f64; 4]) -> Result<(), MoveError> {
        for (i, t) in target.iter().enumerate() {
            let s = &self.settings[i];
            if i != ROT && (*t < s.min - 1e-9 || *t > s.max + 1e-9) {
                return Err(MoveError::Limit);
            }
        }
        Ok(())
    }

    /// Starts a move of the axes to `target` (others stay); `kind` is what to report.
    pub fn move_to(&mut self, kind: JobKind, now: f64, target: [f64; 4]) -> Result<f64, MoveError> {
        if self.busy() {
            return Err(MoveError::Busy);
        }
        if !self.homed {
            return Err(MoveError::NoRef);
        }
        self.check_target(&target)?;
        let from = self.positions(now);
        // The controller allows its own positioning error (0.05°, several read-back σ) as slack,
        // so a target exactly at the limit, and the paths to and from it, are allowed. A path may
        // start inside that (after a read-back error) as long as it never comes closer than it starts.
        let clear = self.occlusion_min - POSITION_SLACK_DEG;
        let path_clear = clear.min(phase_angle(from[INC], from[RCV], from[TILT]) - 1e-6);
        if phase_angle(target[INC], target[RCV], target[TILT]) < clear || closest_approach(&from, &target) < path_clear
        {
            return Err(MoveError::Occluded);
        }
        for i in 0..4 {
            self.errors[i] &= !(ErrorWord::POS_LIMIT | ErrorWord::NEG_LIMIT);
        }
        Ok(self.start_job(kind, now, target))
    }

    /// Stops the running job where the axes are now. Returns what was stopped.
    pub fn stop(&mut self, now: f64) -> Option<JobKind> {
        let kind = self.job.as_ref().map(|j| j.kind)?;
        self.pos = self.positions(now);
        self.job = None;
        if kind == JobKind::Home {
            self.homed = false;
        }
        Some(kind)
    }

    /// Makes the running job stop on a limit switch of its fastest-moving axis
    /// at `fraction` of its motion time. False if there is no job or no motion.
    pub fn arm_limit_trip(&mut self, fraction: f64) -> bool {
        let Some(job) = self.job.as_mut() else {
            return false;
        };
        let Some(axis) = (0..4).filter(|&i| job.from[i] != job.to[i]).max_by(|&a, &b| {
            (job.to[a] - job.from[a])
                .abs()
                .total_cmp(&(job.to[b] - job.from[b]).abs())
        }) else {
            return false;
        };
        let t = ceil_ms(job.start + (job.move_end - job.start) * fraction);
        job.limit_at = Some((t, axis));
        true
    }

    /// Time of the running job's next event.
    pub fn next_event(&self) -> Option<f64> {
        self.job
            .as_ref()
            .map(|j| j.limit_at.map_or(j.done_at, |(t, _)| t.min(j.done_at)))
    }

    /// Finishes the job if its event is due at `now`.
    pub fn poll(&mut self, now: f64) -> Option<JobEnd> {
        let job = self.job.clone()?;
        if let Some((t, axis)) = job.limit_at
            && now >= t
        {
            self.pos = self.positions(t);
            self.job = None;
            self.errors[axis] |= if job.to[axis] > job.from[axis] {
                ErrorWord::POS_LIMIT
            } else {
                ErrorWord::NEG_LIMIT
            };
            return Some(JobEnd::Limit(job.kind, axis));
        }
        if now < job.done_at {
            return None;
        }
        let mut p = job.to;
        for (i, v) in p.iter_mut().enumerate() {
            if job.from[i] != job.to[i] || job.kind == JobKind::Home {
                *v += self.readback_error(i, *v);
            }
        }
        p[ROT] = p[ROT].rem_euclid(360.0);
        self.pos = p;
        self.job = None;
        if job.kind == JobKind::Home {
            self.homed = true;
        }
        Some(JobEnd::Done(job.kind))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn homed() -> Goniometer {
        let mut g = Goniometer::new(&MotionConfig::default(), 1);
        let t = g.home(0.0).unwrap();
        assert_eq!(g.poll(t), Some(JobEnd::Done(JobKind::Home)));
        g
    }

    #[test]
    fn moves_before_homing_are_refused() {
        let mut g = Goniometer::new(&MotionConfig::default(), 1);
        assert_eq!(
            g.move_to(JobKind::Move(0), 0.0, [30.0, 0.0, 0.0, 0.0]),
            Err(MoveError::NoRef)
        );
    }

    #[test]
    fn occluded_target_and_path_are_refused() {
        let mut g = homed();
        let t = 100.0;
        assert_eq!(
            g.move_to(JobKind::Move(0), t, [0.0, 0.0, 0.0, 0.0]),
            Err(MoveError::Occluded)
        );
        // From θv = +30 to −30 at θi = 0 the detector would cross the source.
        assert_eq!(
            g.move_to(JobKind::Move(0), t, [0.0, -30.0, 0.0, 0.0]),
            Err(MoveError::Occluded)
        );
        // Going round it with the tilt raised is allowed.
        let done = g.move_to(JobKind::Move(0), t, [0.0, 30.0, 10.0, 0.0]).unwrap();
        g.poll(done);
        assert!(g.move_to(JobKind::Move(0), done, [0.0, -30.0, 10.0, 0.0]).is_ok());
    }

    #[test]
    fn read_back_scatters_around_the_target_and_repeats() {
        let mut g = homed();
        let mut t = 10.0;
        let target = [45.0, 20.0, 0.0, 90.0];
        t = g.move_to(JobKind::Move(0), t, target).unwrap();
        g.poll(t);
        let first = g.positions(t);
        for i in 0..4 {
            assert!((first[i] - target[i]).abs() < 0.05, "{first:?}");
        }
        t = g.move_to(JobKind::Move(0), t, [30.0, 10.0, 0.0, 0.0]).unwrap();
        g.poll(t);
        t = g.move_to(JobKind::Move(0), t, target).unwrap();
        g.poll(t);
        assert_eq!(g.positions(t), first);
    }

    #[test]
    fn limit_trip_stops_the_move_part_way() {
        let mut g = homed();
        let done = g.move_to(JobKind::Move(2), 10.0, [0.0, 80.0, 0.0, 0.0]).unwrap();
        assert!(g.arm_limit_trip(0.5));
        let t = g.next_event().unwrap();
        assert!(t < done);
        assert_eq!(g.poll(t), Some(JobEnd::Limit(JobKind::Move(2), RCV)));
        let p = g.positions(t);
        assert!(p[RCV] > 30.0 && p[RCV] < 80.0);
        assert_eq!(g.errors[RCV], ErrorWord::POS_LIMIT);
    }

    #[test]
    fn rotation_takes_the_short_way_and_wraps() {
        let mut g = homed();
        let t = g.move_to(JobKind::Move(4), 0.0, [0.0, 30.0, 0.0, 350.0]).unwrap();
        // 10° the short way: a triangular profile well under a second plus settle.
        assert!(t < 1.5, "{t}");
        g.poll(t);
        assert!((g.positions(t)[ROT] - 350.0).abs() < 0.05);
    }
}
