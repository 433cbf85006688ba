//! Adaptive sweeps: measure where the fit learns most (`[adaptive]` in the plan, `gonio sweep --adaptive`).
//!
//! Pure. The plan's grid is the set of candidates. Round 0 is a coarse pass
//! (a few incidences and views per orientation); after each round every
//! chosen model is fitted to the rows so far, and the next batch is chosen:
//!
//! - **information**: the candidate that most raises log det of the Fisher
//!   information of the best-fitting model's parameters (D-optimal design),
//!   per second of instrument time it costs from where the instrument is
//!   (motion, scan, a white at a new incidence), picked greedily, the
//!   information updated after each pick;
//! - **discrimination**: while two models are not yet told apart by their
//!   χ², a share of the batch where their predictions differ most against
//!   the noise (Hunter and Reiner's criterion), per second;
//! - **residual**: when even the best model does not fit (reduced χ² above
//!   `misfit_chi2`), the model is wrong and its uncertainties mean little, so
//!   the batch fills the grid where the residuals are largest instead;
//! - **rest**: once such filling has left no open point further than four of
//!   the grid's steps from a row, the residuals no longer find holes worth a
//!   round, and the rest of the grid is measured in one pass; without a
//!   budget that could stop the sweep first, at once (the sweep will measure
//!   every point whatever their order, so rounds would buy only longer moves).
//!
//! A round's choice is a function of the plan, the seed and the rows of the
//! rounds before it, nothing else, so a resumed or replayed session chooses as
//! the original did (see [`Chooser::next`]). The residuals are those of the
//! fit's objective (`fit::Prepared`): r = ln(1 + f·cos θi) − ln(1 + y·cos θi);
//! a row's noise in it is its counting uncertainty carried to Y (`u_beta_rel`,
//! that of β at the luminance peak, times `Weights::y_noise_factor`, as if
//! every channel were as noisy) with `noise_floor_rel` added in quadrature,
//! through the same transform.

use std::collections::BTreeSet;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::plan::{HOME, Plan, Point, SweepConfig};
use super::references::{Clock, Timeline};
use crate::brdf::models::{Model, any_model};
use crate::domain::{Interval, OutOfDomain};
use crate::fit::{self, FitConfig, Row, Spec, Tie};
use crate::units::{Vec3, sample_directions};

/// `[adaptive]`: whether and how the sweep chooses its points as it goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveConfig {
    /// Choose the points adaptively (`gonio sweep --adaptive` sets it).
    pub enabled: bool,
    /// Models fitted after each round; the best (lowest reduced χ²) guides the
    /// design, and the two best are discriminated.
    pub models: Vec<String>,
    /// Stop when every free parameter's standard uncertainty from the points'
    /// noise is below this fraction (see [`Assessment::rel_u`]).
    pub target_rel_uncertainty: f64,
    /// Stop after this many points (0: the whole grid).
    pub max_points: usize,
    /// Spend at most this long by the plan's timing model, s (0: no limit):
    /// a batch is cut where it would pass the budget, and the sweep stops when
    /// nothing more fits.
    pub max_time_s: f64,
    /// How many times longer a scan and its exchanges take than the plan's
    /// timing model says, for the time budget and the candidates' costs.
    /// 0: 1 on a GSP instrument; on a rig, whose detector the model does not
    /// describe, what a dry run of the grid on its simulated devices finds
    /// (the session records the value used).
    pub time_scale: f64,
    /// Points per round after the coarse pass.
    pub batch: usize,
    /// Incidences of the coarse pass, spread over the grid's.
    pub coarse_incidences: usize,
    /// Views per incidence of the coarse pass, spread over the grid's.
    pub coarse_views: usize,
    /// Reduced χ² of the best model above which it is taken not to fit.
    pub misfit_chi2: f64,
    /// Relative noise added in quadrature to each row's counting uncertainty:
    /// what repeating a point would scatter by beyond the counts (pointing, lamp).
    pub noise_floor_rel: f64,
    /// Share of a batch spent telling the two best models apart while they are not.
    pub discriminate_share: f64,
    /// Restarts of each round's fits.
    pub restarts: usize,
    /// Seed of the rounds' fits.
    pub seed: u64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        AdaptiveConfig {
            enabled: false,
            models: vec!["microcylinder".into(), "silk-ward".into()],
            target_rel_uncertainty: 0.02,
            max_points: 0,
            max_time_s: 0.0,
            time_scale: 0.0,
            batch: 24,
            coarse_incidences: 3,
            coarse_views: 9,
            misfit_chi2: 4.0,
            noise_floor_rel: 0.002,
            discriminate_share: 0.25,
            restarts: 4,
            seed: 1,
        }
    }
}

impl AdaptiveConfig {
    /// Checks every value against its domain, naming its key.
    pub fn validate(&self) -> Result<(), OutOfDomain> {
        if self.models.is_empty() {
            return Err(OutOfDomain::new("adaptive.models", "name at least one model"));
        }
        for m in &self.models {
            any_model(m).map_err(|e| OutOfDomain::new("adaptive.models", e.to_string()))?;
        }
        Interval::above(0.0, 1.0).check("adaptive.target_rel_uncertainty", self.target_rel_uncertainty)?;
        Interval::closed(0.0, 1e7).check("adaptive.max_time_s", self.max_time_s)?;
        Interval::closed(0.0, 1e3).check("adaptive.time_scale", self.time_scale)?;
        Interval::closed(1.0, 1000.0).check("adaptive.batch", self.batch as f64)?;
        Interval::closed(1.0, 100.0).check("adaptive.coarse_incidences", self.coarse_incidences as f64)?;
        Interval::closed(2.0, 1000.0).check("adaptive.coarse_views", self.coarse_views as f64)?;
        Interval::above(1.0, 1e6).check("adaptive.misfit_chi2", self.misfit_chi2)?;
        Interval::closed(0.0, 0.5).check("adaptive.noise_floor_rel", self.noise_floor_rel)?;
        Interval::PROBABILITY.check("adaptive.discriminate_share", self.discriminate_share)?;
        let r = fit::RESTARTS;
        Interval::closed(*r.start() as f64, *r.end() as f64).check("adaptive.restarts", self.restarts as f64)?;
        Ok(())
    }
}

/// A measured point as the chooser sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The plan point it was measured for.
    pub point: Point,
    /// Sample-frame θi, φi, θo, φo of the read-back pose, degrees.
    pub angles: [f64; 4],
    /// f_r from Y, sr⁻¹.
    pub fr: f64,
    /// Relative counting uncertainty of the row (`u_beta_rel`).
    pub u_rel: f64,
}

impl Observation {
    /// The sample-frame directions to the source and the detector.
    pub fn directions(&self) -> (Vec3, Vec3) {
        let a = self.angles;
        (Vec3::from_polar_deg(a[0], a[1]), Vec3::from_polar_deg(a[2], a[3]))
    }
}

/// Why a point was chosen.
#[derive(Debug, Clone, PartialEq)]
pub enum Reason {
    /// Part of the coarse pass.
    Coarse,
    /// Most information about `model`'s parameters per second: the gain in
    /// log det of the Fisher information, nats.
    Information {
        /// The model.
        model: &'static str,
        /// Gain, nats.
        gain: f64,
    },
    /// Where two models' predictions differ most against the noise: (Δr/σ)².
    Discriminate {
        /// The best model.
        best: &'static str,
        /// The second best.
        second: &'static str,
        /// (Δr/σ)².
        score: f64,
    },
    /// The best model does not fit: beside the largest residual, in the largest gap.
    Residual {
        /// |r/σ| of the nearest row.
        z: f64,
        /// Distance to the nearest row, degrees.
        gap_deg: f64,
    },
    /// The best model does not fit, and either no budget can stop the sweep
    /// before the grid's end or no open point is further than [`REST_STEPS`]
    /// of the grid's steps from a row: the rest of the grid, in one pass.
    Rest {
        /// |r/σ| of the nearest row.
        z: f64,
        /// Distance to the nearest row, degrees.
        gap_deg: f64,
        /// Taken because no budget can stop the sweep (else because the holes are closed).
        unbudgeted: bool,
    },
}

impl Reason {
    /// The reason's name and its detail, for `adaptive.csv`.
    pub fn describe(&self) -> (&'static str, String, f64) {
        match self {
            Reason::Coarse => ("coarse", String::new(), 0.0),
            Reason::Information { model, gain } => ("information", (*model).into(), *gain),
            Reason::Discriminate { best, second, score } => ("discriminate", format!("{best} vs {second}"), *score),
            Reason::Residual { z, gap_deg } => ("residual", format!("gap {gap_deg:.1} deg"), *z),
            Reason::Rest { z, gap_deg, .. } => ("rest", format!("gap {gap_deg:.1} deg"), *z),
        }
    }
}

/// A chosen point and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Pick {
    /// The point.
    pub point: Point,
    /// Why.
    pub reason: Reason,
}

/// Why an adaptive sweep ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// Every free parameter's uncertainty is below the target.
    Target,
    /// The point budget is spent.
    Points,
    /// The time budget is spent.
    Time,
    /// Every point of the grid is measured.
    Grid,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StopReason::Target => "every parameter's uncertainty is below the target",
            StopReason::Points => "the point budget is spent",
            StopReason::Time => "the time budget is spent",
            StopReason::Grid => "every point of the grid is measured",
        })
    }
}

/// A model fitted to the rows of the rounds so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    /// The model.
    pub model: &'static str,
    /// Rows fitted.
    pub n: usize,
    /// χ² of the residuals against the rows' noise, over n − k.
    pub chi2_red: f64,
    /// Each parameter: name, value, and its relative standard uncertainty from
    /// the noise (inflated by √χ²/ν when that exceeds 1); None when pinned at a
    /// bound or tied. Relative to |value| for a log-scaled parameter, to the
    /// larger of |value| and a tenth of the search range for a linear one, and
    /// to a quarter turn (90°) for the yarn axis φ0.
    pub rel_u: Vec<(&'static str, f64, Option<f64>)>,
}

impl Assessment {
    /// The largest relative uncertainty and its parameter.
    pub fn worst(&self) -> Option<(&'static str, f64)> {
        self.rel_u.iter().filter_map(|(n, _, u)| u.map(|u| (*n, u))).fold(
            None,
            |w: Option<(&str, f64)>, (n, u)| match w {
                Some((_, wu)) if wu >= u || u.is_nan() => w,
                _ => Some((n, u)),
            },
        )
    }
}

/// What a round decided.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Measure these, in this order.
    Measure(Vec<Pick>),
    /// Stop.
    Stop(StopReason),
}

/// One round: the fits it judged by and what it decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Round {
    /// 0 for the coarse pass.
    pub index: usize,
    /// The models fitted, best first (empty for the coarse pass).
    pub assessed: Vec<Assessment>,
    /// Whether the best model fits (reduced χ² at most `misfit_chi2`).
    pub fits: bool,
    /// What to do next.
    pub decision: Decision,
}

/// A candidate point with its geometry.
struct Cand {
    point: Point,
    l: Vec3,
    v: Vec3,
}

/// A model fitted, with what the design needs of it.
struct Fitted {
    model: &'static dyn Model,
    params: Vec<f64>,
    /// Free, unpinned parameters and the scale each is judged against.
    free: Vec<(usize, f64)>,
    chi2: f64,
    /// The Fisher information of the rows fitted, in the free parameters (scaled).
    info: DMatrix<f64>,
    /// Each row fitted: its point and |r/σ|.
    z: Vec<(Point, f64)>,
    assessment: Assessment,
}

/// A batch being chosen: the candidates, which are taken, and what each
/// would cost to add.
struct Batch<'c> {
    cands: &'c [Cand],
    taken: Vec<bool>,
    /// Motion to each candidate from the nearest pose on the batch's path, s.
    travel: Vec<f64>,
    /// Orientations and (orientation, incidence) pairs already measured or in the batch.
    refs: BTreeSet<i64>,
}

impl<'c> Batch<'c> {
    /// An empty batch starting at `at`, after `chosen`.
    fn new(ch: &Chooser, cands: &'c [Cand], chosen: &[Point], at: &[f64; 4]) -> Batch<'c> {
        let mut b = Batch {
            cands,
            taken: vec![false; cands.len()],
            travel: vec![f64::INFINITY; cands.len()],
            refs: chosen.iter().flat_map(|p| [p.key().0, key2(p)]).collect(),
        };
        b.extend_path(ch, at);
        b
    }

    /// Adds `pose` to the path: each candidate's `travel` becomes the motion from the nearest pose on it.
    fn extend_path(&mut self, ch: &Chooser, pose: &[f64; 4]) {
        for (t, c) in self.travel.iter_mut().zip(self.cands) {
            *t = t.min(ch.travel_s(pose, &c.point.pose()));
        }
    }

    /// Seconds candidate `j` adds: its scan, a white if its orientation and
    /// incidence are new, and the motion to it from the nearest pose on the
    /// path. The batch is ordered afterwards ([`Chooser::order`]), so a point
    /// costs what attaching it to the path costs, not the move from the last pick.
    fn cost_s(&self, ch: &Chooser, j: usize) -> f64 {
        let white = if self.refs.contains(&key2(&self.cands[j].point)) {
            0.0
        } else {
            ch.clock.scan_s() + REFERENCE_S
        };
        ch.clock.scan_s() + self.travel[j] + white
    }

    /// The candidates not yet taken.
    fn open(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.cands.len()).filter(|j| !self.taken[*j])
    }

    /// Takes candidate `j` for `reason`.
    fn take(&mut self, ch: &Chooser, j: usize, reason: Reason) -> Pick {
        let point = self.cands[j].point;
        self.taken[j] = true;
        self.extend_path(ch, &point.pose());
        self.refs.insert(key2(&point));
        Pick { point, reason }
    }
}

/// Seconds a white at an incidence not yet visited adds beyond its scan (its
/// stop in a pass: the move, the holder), as a candidate's cost counts it.
const REFERENCE_S: f64 = 3.0;

/// Chooses the rounds of an adaptive sweep over a plan's grid.
pub struct Chooser<'a> {
    cfg: &'a AdaptiveConfig,
    plan: &'a Plan,
    clock: Clock<'a>,
    models: Vec<&'static dyn Model>,
    /// u(Y)/u(β at the luminance peak).
    y_noise: f64,
    max_theta: f64,
    /// The grid's step: the least distance between two of its points, degrees.
    step_deg: f64,
}

impl<'a> Chooser<'a> {
    /// A chooser for `plan`, made from `sweep` (whose `[adaptive]` is checked).
    pub fn new(sweep: &'a SweepConfig, plan: &'a Plan) -> Result<Chooser<'a>, OutOfDomain> {
        let cfg = &sweep.adaptive;
        cfg.validate()?;
        let models = cfg
            .models
            .iter()
            .map(|m| any_model(m).map_err(|e| OutOfDomain::new("adaptive.models", e.to_string())))
            .collect::<Result<_, _>>()?;
        Ok(Chooser {
            cfg,
            plan,
            clock: Clock::new(sweep).with_scans_scaled(if cfg.time_scale > 0.0 { cfg.time_scale } else { 1.0 }),
            models,
            y_noise: crate::color::Weights::new(sweep.colorimetry).y_noise_factor(),
            max_theta: 85.0,
            step_deg: grid_step(plan),
        })
    }

    /// This chooser with its candidates' moves and its budget's timeline
    /// straight past the source where `straight` (an instrument whose arms
    /// pass each other, [`Clock::going_straight`]), as the runner moves them.
    pub fn going_straight(self, straight: bool) -> Chooser<'a> {
        Chooser {
            clock: self.clock.going_straight(straight),
            ..self
        }
    }

    /// The most points the sweep may measure.
    pub fn point_budget(&self) -> usize {
        match self.cfg.max_points {
            0 => self.plan.steps.len(),
            n => n.min(self.plan.steps.len()),
        }
    }

    /// Round 0: per orientation, `coarse_incidences` of the grid's incidences
    /// and at each `coarse_views` of its views, evenly spread, in a serpentine from home.
    pub fn coarse(&self) -> Round {
        let spread = |values: &[f64], n: usize| -> Vec<f64> {
            if values.len() <= n {
                return values.to_vec();
            }
            let mut out: Vec<f64> = (0..n)
                .map(|k| values[((k as f64) * (values.len() - 1) as f64 / (n - 1).max(1) as f64).round() as usize])
                .collect();
            out.dedup();
            out
        };
        let incs = spread(&self.plan.incidences, self.cfg.coarse_incidences);
        let mut picks = Vec::new();
        for &o in &self.plan.orientations {
            for &inc in &incs {
                let views: Vec<f64> = self
                    .plan
                    .steps
                    .iter()
                    .map(|s| s.point)
                    .filter(|p| p.orientation == o && p.inc == inc)
                    .map(|p| p.rcv)
                    .collect();
                let mut sorted = views.clone();
                sorted.sort_by(f64::total_cmp);
                let keep = spread(&sorted, self.cfg.coarse_views);
                picks.extend(views.iter().filter(|v| keep.contains(v)).map(|&rcv| Pick {
                    point: Point {
                        orientation: o,
                        inc,
                        rcv,
                    },
                    reason: Reason::Coarse,
                }));
            }
        }
        picks.truncate(self.point_budget());
        self.order(&mut picks, &HOME);
        Round {
            index: 0,
            assessed: vec![],
            fits: true,
            decision: Decision::Measure(picks),
        }
    }

    /// Instrument seconds the points of `rounds`, measured in order from
    /// home, take by the plan's timing model: moves (round the source where
    /// needed), scans, and the darks and whites the plan's reference schedule
    /// takes, each round measured on its own as the runner does ([`Timeline`]),
    /// and the park at the end.
    pub fn estimate_s(&self, rounds: &[Vec<Point>]) -> f64 {
        Self::parked_s(self.measured(rounds))
    }

    /// The timeline after measuring `rounds`, each on its own, from home.
    fn measured(&self, rounds: &[Vec<Point>]) -> Timeline<'a> {
        let mut t = Timeline::on(self.clock);
        for r in rounds {
            t.measure(r);
        }
        t
    }

    /// Seconds when `t`'s instrument is parked.
    fn parked_s(mut t: Timeline) -> f64 {
        t.park();
        t.t
    }

    /// Seconds of motion from `a` to `b`, round the source where the straight path would pass it.
    fn travel_s(&self, a: &[f64; 4], b: &[f64; 4]) -> f64 {
        self.clock.travel_s(a, b)
    }

    /// Puts a batch in an order that never doubles back: orientations in
    /// the plan's order, incidences ascending, the views of each incidence
    /// swept from the end nearer the detector (serpentine); each level
    /// reversed when its other end is nearer where the instrument is.
    fn order(&self, picks: &mut Vec<Pick>, at: &[f64; 4]) {
        let mut rest: Vec<Pick> = std::mem::take(picks);
        let mut pos = *at;
        let near = |pos: &[f64; 4], a: f64, b: f64, axis: usize| (pos[axis] - a).abs() <= (pos[axis] - b).abs();
        let mut orients: Vec<f64> = self
            .plan
            .orientations
            .iter()
            .copied()
            .filter(|o| rest.iter().any(|p| p.point.orientation == *o))
            .collect();
        if let (Some(&a), Some(&b)) = (orients.first(), orients.last())
            && !near(&pos, a, b, 3)
        {
            orients.reverse();
        }
        for o in orients {
            let mut incs: Vec<f64> = rest
                .iter()
                .filter(|p| p.point.orientation == o)
                .map(|p| p.point.inc)
                .collect();
            incs.sort_by(f64::total_cmp);
            incs.dedup();
            if let (Some(&a), Some(&b)) = (incs.first(), incs.last())
                && !near(&pos, a, b, 0)
            {
                incs.reverse();
            }
            for inc in incs {
                let (mut row, others): (Vec<Pick>, Vec<Pick>) = rest
                    .into_iter()
                    .partition(|p| p.point.orientation == o && p.point.inc == inc);
                rest = others;
                row.sort_by(|a, b| a.point.rcv.total_cmp(&b.point.rcv));
                if let (Some(a), Some(b)) = (row.first(), row.last())
                    && !near(&pos, a.point.rcv, b.point.rcv, 1)
                {
                    row.reverse();
                }
                if let Some(last) = row.last() {
                    pos = last.point.pose();
                }
                picks.extend(row);
            }
        }
        picks.extend(rest);
    }

    /// The round after `rounds` (the points of each round so far, in the
    /// order measured), from `observed`, the rows measured at those points (a
    /// row of a point not chosen is ignored, so the choice depends on the
    /// rounds before it alone). `index` numbers the round.
    pub fn next(&self, index: usize, rounds: &[Vec<Point>], observed: &[Observation]) -> Round {
        let chosen = &rounds.concat()[..];
        let chosen_keys: BTreeSet<_> = chosen.iter().map(Point::key).collect();
        let observed: Vec<Observation> = observed
            .iter()
            .filter(|o| chosen_keys.contains(&o.point.key()))
            .copied()
            .collect();
        let mut fits: Vec<Fitted> = self
            .models
            .iter()
            .enumerate()
            .filter_map(|(k, m)| self.fit(*m, &observed, self.cfg.seed.wrapping_add((index * 31 + k) as u64)))
            .collect();
        fits.sort_by(|a, b| a.assessment.chi2_red.total_cmp(&b.assessment.chi2_red));
        let assessed: Vec<Assessment> = fits.iter().map(|f| f.assessment.clone()).collect();
        let good = fits
            .first()
            .is_some_and(|f| f.assessment.chi2_red <= self.cfg.misfit_chi2);
        let round = |decision| Round {
            index,
            assessed: assessed.clone(),
            fits: good,
            decision,
        };
        let budget = self.point_budget();
        let cands = self.candidates(&chosen_keys);
        if good
            && fits[0]
                .assessment
                .rel_u
                .iter()
                .all(|(_, _, u)| u.is_none_or(|u| u <= self.cfg.target_rel_uncertainty))
        {
            return round(Decision::Stop(StopReason::Target));
        }
        if cands.is_empty() {
            return round(Decision::Stop(StopReason::Grid));
        }
        if chosen.len() >= budget {
            return round(Decision::Stop(StopReason::Points));
        }
        // The rounds so far, on the timing model: the budget's base, played once.
        let so_far = self.measured(rounds);
        if self.cfg.max_time_s > 0.0 && Self::parked_s(so_far.clone()) >= self.cfg.max_time_s {
            return round(Decision::Stop(StopReason::Time));
        }
        let n = self.cfg.batch.min(budget - chosen.len());
        let at = chosen.last().map_or(HOME, Point::pose);
        let mut batch = Batch::new(self, &cands, chosen, &at);
        let noise = |c: &Cand| nearest(&observed, &c.point).map_or(0.01, |o| o.u_rel);
        let mut picks = match fits.first() {
            Some(best) if good => {
                let undecided = fits
                    .get(1)
                    .filter(|second| second.chi2 - best.chi2 < DECIDED_CHI2 && self.cfg.discriminate_share > 0.0);
                let n_disc = undecided.map_or(0, |_| ((n as f64) * self.cfg.discriminate_share).round() as usize);
                let mut picks = self.information(best, &noise, n - n_disc, &mut batch);
                if let Some(second) = undecided {
                    picks.extend(self.discriminate(best, second, &noise, n_disc, &mut batch));
                }
                picks
            }
            _ => self.residual(fits.first(), &observed, n, budget - chosen.len(), &mut batch),
        };
        self.order(&mut picks, &at);
        if self.cfg.max_time_s > 0.0 {
            // The batch ends where the budget does.
            let with = |picks: &[Pick]| {
                let mut t = so_far.clone();
                t.measure(&picks.iter().map(|p| p.point).collect::<Vec<_>>());
                Self::parked_s(t)
            };
            if picks.iter().any(|p| matches!(p.reason, Reason::Rest { .. })) && with(&picks) > self.cfg.max_time_s {
                // The rest cut by its holes, not its order: the most of the best that fit,
                // from every orientation, rather than the first orientations' whole runs.
                let mut ranked = std::mem::take(&mut picks);
                ranked.sort_by(|a, b| rest_score(b).total_cmp(&rest_score(a)));
                let (mut lo, mut hi) = (0, ranked.len());
                while lo < hi {
                    let k = (lo + hi).div_ceil(2);
                    let mut trial = ranked[..k].to_vec();
                    self.order(&mut trial, &at);
                    if with(&trial) <= self.cfg.max_time_s {
                        (lo, picks) = (k, trial);
                    } else {
                        hi = k - 1;
                    }
                }
            }
            while !picks.is_empty() && with(&picks) > self.cfg.max_time_s {
                picks.pop();
            }
            if picks.is_empty() {
                return round(Decision::Stop(StopReason::Time));
            }
        }
        round(Decision::Measure(picks))
    }

    /// The grid's points not yet chosen, with their directions.
    fn candidates(&self, chosen: &BTreeSet<(i64, i64, i64)>) -> Vec<Cand> {
        self.plan
            .steps
            .iter()
            .map(|s| s.point)
            .filter(|p| !chosen.contains(&p.key()))
            .map(|point| {
                let (l, v) = sample_directions(point.inc, point.rcv, 0.0, point.orientation);
                Cand { point, l, v }
            })
            .collect()
    }

    /// Fits `m` to `observed` and judges its parameters' uncertainty; None with too few rows.
    fn fit(&self, m: &'static dyn Model, observed: &[Observation], seed: u64) -> Option<Fitted> {
        let rows: Vec<(Point, fit::Sample, f64)> = observed
            .iter()
            .filter_map(|o| {
                let row = Row {
                    geometry: o.angles,
                    fr: o.fr,
                    orientation: o.point.orientation,
                    xyz: None,
                };
                match fit::Dataset::entry(row, self.max_theta) {
                    fit::Entry::Kept(s) => Some((o.point, s, o.u_rel)),
                    _ => None,
                }
            })
            .collect();
        let ps = m.params();
        let ties: Vec<Tie> = if self.plan.orientations.len() > 1 {
            vec![Tie::Free; ps.len()]
        } else {
            fit::isotropic_ties(m)
        };
        let n_free = ties.iter().filter(|t| **t == Tie::Free).count();
        if rows.len() <= n_free {
            return None;
        }
        let samples: Vec<fit::Sample> = rows.iter().map(|r| r.1).collect();
        let fcfg = FitConfig {
            restarts: self.cfg.restarts,
            ..FitConfig::default()
        };
        let f = fit::fit(Spec { model: m, ties: &ties }, &samples, &fcfg, seed, &mut |_| {});
        let free: Vec<(usize, f64)> = (0..ps.len())
            .filter(|i| ties[*i] == Tie::Free && !f.pinned.contains(&ps[*i].name))
            .map(|i| (i, judged_against(&ps[i], f.params[i])))
            .collect();
        let mut info = DMatrix::<f64>::zeros(free.len(), free.len());
        let mut z = Vec::with_capacity(rows.len());
        for (point, s, u) in &rows {
            let (r, g, sigma) = self.residual_row(m, &f.params, &free, s.l, s.v, Some(s.y), *u);
            z.push((*point, (r / sigma).abs()));
            let g = DVector::from_vec(g) / sigma;
            info += &g * g.transpose();
        }
        let chi2: f64 = z.iter().map(|(_, z)| z * z).sum();
        let dof = (rows.len() - free.len()).max(1) as f64;
        let chi2_red = chi2 / dof;
        let cov = pseudo_inverse(&info) * chi2_red.max(1.0);
        let mut rel_u: Vec<(&'static str, f64, Option<f64>)> =
            ps.iter().zip(&f.params).map(|(q, v)| (q.name, *v, None)).collect();
        for (k, (i, _)) in free.iter().enumerate() {
            rel_u[*i].2 = Some(cov[(k, k)].max(0.0).sqrt());
        }
        Some(Fitted {
            model: m,
            params: f.params,
            free,
            chi2,
            info,
            z,
            assessment: Assessment {
                model: m.name(),
                n: rows.len(),
                chi2_red,
                rel_u,
            },
        })
    }

    /// The residual (0 without a measured value), its gradient in the free
    /// parameters (each scaled by the value it is judged against) and its noise.
    #[allow(clippy::too_many_arguments)]
    fn residual_row(
        &self,
        m: &dyn Model,
        p: &[f64],
        free: &[(usize, f64)],
        l: Vec3,
        v: Vec3,
        y: Option<f64>,
        u_rel: f64,
    ) -> (f64, Vec<f64>, f64) {
        let c = l.z.max(0.0);
        let f0 = m.eval(p, l, v);
        let ps = m.params();
        let g = free
            .iter()
            .map(|&(i, scale)| {
                let h = 1e-5 * scale;
                let (lo, hi) = (ps[i].lo, ps[i].hi);
                let up = p[i] + h <= hi || ps[i].name == "phi0_deg";
                let down = p[i] - h >= lo || ps[i].name == "phi0_deg";
                let at = |d: f64| {
                    let mut q = p.to_vec();
                    q[i] += d;
                    m.eval(&q, l, v)
                };
                let df = match (up, down) {
                    (true, true) => (at(h) - at(-h)) / (2.0 * h),
                    (true, false) => (at(h) - f0) / h,
                    _ => (f0 - at(-h)) / h,
                };
                c * df / (1.0 + f0 * c) * scale
            })
            .collect();
        let value = y.unwrap_or(f0);
        let r = y.map_or(0.0, |y| (1.0 + f0 * c).ln() - (1.0 + y * c).ln());
        let u = ((u_rel * self.y_noise).powi(2) + self.cfg.noise_floor_rel.powi(2)).sqrt();
        let sigma = (value.max(0.0) * c / (1.0 + value.max(0.0) * c) * u).max(1e-12);
        (r, g, sigma)
    }

    /// Greedy D-optimal picks: the largest gain in log det of the Fisher
    /// information per second, the information updated after each pick.
    fn information(&self, best: &Fitted, noise: &dyn Fn(&Cand) -> f64, n: usize, batch: &mut Batch) -> Vec<Pick> {
        let mut inv = pseudo_inverse(&best.info);
        let rows: Vec<DVector<f64>> = batch
            .cands
            .iter()
            .map(|c| {
                let (_, g, s) = self.residual_row(best.model, &best.params, &best.free, c.l, c.v, None, noise(c));
                DVector::from_vec(g) / s
            })
            .collect();
        let mut picks = Vec::new();
        for _ in 0..n {
            let gain = |j: usize| (1.0 + (rows[j].transpose() * &inv * &rows[j])[(0, 0)].max(0.0)).ln();
            let Some((j, _)) = best_of(batch.open().map(|j| (j, gain(j) / batch.cost_s(self, j)))) else {
                break;
            };
            let gain = gain(j);
            // Sherman–Morrison: the inverse information after measuring candidate j.
            let ig = &inv * &rows[j];
            let denom = 1.0 + (rows[j].transpose() * &ig)[(0, 0)];
            inv -= &ig * ig.transpose() / denom;
            picks.push(batch.take(
                self,
                j,
                Reason::Information {
                    model: best.model.name(),
                    gain,
                },
            ));
        }
        picks
    }

    /// Greedy picks where the two models' predictions differ most against the noise, per second.
    fn discriminate(
        &self,
        best: &Fitted,
        second: &Fitted,
        noise: &dyn Fn(&Cand) -> f64,
        n: usize,
        batch: &mut Batch,
    ) -> Vec<Pick> {
        let scores: Vec<f64> = batch
            .cands
            .iter()
            .map(|c| {
                let (_, _, s) = self.residual_row(best.model, &best.params, &[], c.l, c.v, None, noise(c));
                let cos = c.l.z.max(0.0);
                let r = |f: &Fitted| (1.0 + f.model.eval(&f.params, c.l, c.v) * cos).ln();
                ((r(best) - r(second)) / s).powi(2)
            })
            .collect();
        let mut picks = Vec::new();
        for _ in 0..n {
            let Some((j, _)) = best_of(batch.open().map(|j| (j, scores[j] / batch.cost_s(self, j)))) else {
                break;
            };
            let reason = Reason::Discriminate {
                best: best.model.name(),
                second: second.model.name(),
                score: scores[j],
            };
            picks.push(batch.take(self, j, reason));
        }
        picks
    }

    /// Greedy picks that fill the grid where the best model's residuals are
    /// largest: each candidate scored by |r/σ| of its nearest row times the
    /// square of its distance from it, per second; a pick counts as a row with
    /// its neighbour's residual, so the next fills another gap. Once no open
    /// candidate is further than [`REST_STEPS`] grid steps from a row, the batch
    /// is the rest of the grid (up to `limit`, the best scored): a round of
    /// `n` picks would then cross the grid for points that all sit beside a
    /// row, and the rounds left would cross it again and again. Without a
    /// time budget and with `limit` holding every open point, the batch is
    /// the rest of the grid at once: the sweep will measure all of it, and
    /// one pass is the quickest order.
    ///
    /// The square is the area of (incidence, view) the pick takes from the
    /// hole around it. A model that does not fit ends where the rows put their
    /// weight, so rows clustered where it fits worst drag it away from the fit
    /// of the whole grid; by area, a pick goes to the largest holes first, and
    /// the residuals choose between holes of like size.
    fn residual(
        &self,
        best: Option<&Fitted>,
        observed: &[Observation],
        n: usize,
        limit: usize,
        batch: &mut Batch,
    ) -> Vec<Pick> {
        // Without a fit (too few rows), every row counts alike.
        let mut known: Vec<(Point, f64)> = match best {
            Some(b) => b.z.clone(),
            None => observed.iter().map(|o| (o.point, 1.0)).collect(),
        };
        // The nearest row to each open candidate: its distance and residual.
        let nearest_rows = |known: &[(Point, f64)], batch: &Batch| -> Vec<(usize, f64, f64)> {
            batch
                .open()
                .filter_map(|j| {
                    let p = &batch.cands[j].point;
                    known
                        .iter()
                        .map(|(q, z)| (distance(q, p), *z))
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                        .map(|(d, z)| (j, d, z))
                })
                .collect()
        };
        let score = |batch: &Batch, j: usize, d: f64, z: f64| hole_score(z, d) / batch.cost_s(self, j);
        let near = nearest_rows(&known, batch);
        let unbudgeted = self.unbudgeted(limit, near.len());
        if !known.is_empty() && (unbudgeted || self.holes_closed(&near)) {
            let mut rest: Vec<(usize, f64, f64, f64)> =
                near.iter().map(|&(j, d, z)| (j, d, z, score(batch, j, d, z))).collect();
            // Best first, ties in the grid's order: the same rest on every run.
            rest.sort_by(|a, b| b.3.total_cmp(&a.3).then(a.0.cmp(&b.0)));
            rest.truncate(limit);
            rest.sort_by_key(|r| r.0);
            // Not `Batch::take`: no pick's cost follows from another here (they are
            // scored above and ordered after), and extending the path by each of a
            // thousand picks costs a million routes.
            return rest
                .into_iter()
                .map(|(j, d, z, _)| Pick {
                    point: batch.cands[j].point,
                    reason: Reason::Rest {
                        z,
                        gap_deg: d,
                        unbudgeted,
                    },
                })
                .collect();
        }
        let mut picks = Vec::new();
        let mut near = Some(near);
        for _ in 0..n {
            let near = near.take().unwrap_or_else(|| nearest_rows(&known, batch));
            let scored = near.iter().map(|&(j, d, z)| (j, score(batch, j, d, z)));
            let Some((j, _)) = best_of(scored) else { break };
            let Some(&(_, d, z)) = near.iter().find(|n| n.0 == j) else {
                break;
            };
            known.push((batch.cands[j].point, z));
            picks.push(batch.take(self, j, Reason::Residual { z, gap_deg: d }));
        }
        picks
    }
}

impl Chooser<'_> {
    /// True when neither budget can stop the sweep before the `open` points
    /// left: with `limit` more points allowed and no time budget, the sweep
    /// will measure every one of them, so the order of a fill buys nothing
    /// and one pass is the quickest. (A misfit only grows plainer with more
    /// rows, so a fill is not undone by a later fit.)
    fn unbudgeted(&self, limit: usize, open: usize) -> bool {
        self.cfg.max_time_s == 0.0 && limit >= open
    }

    /// True when no open candidate of `near` (index, distance to its nearest
    /// row, that row's |r/σ|) is further than [`REST_STEPS`] grid steps from a row.
    fn holes_closed(&self, near: &[(usize, f64, f64)]) -> bool {
        near.iter().all(|&(_, d, _)| d <= REST_STEPS * self.step_deg + 1e-9)
    }
}

/// What filling a hole is worth, before its seconds: |r/σ| of the nearest row
/// times the area the pick takes from the hole, the square of its distance
/// `gap_deg` from that row (see [`Chooser::residual`]).
fn hole_score(z: f64, gap_deg: f64) -> f64 {
    z * gap_deg.min(90.0).powi(2)
}

/// What a rest pick is worth when a time budget cuts the rest: its
/// [`hole_score`], without the seconds (which depend on the picks around it).
fn rest_score(p: &Pick) -> f64 {
    match p.reason {
        Reason::Rest { z, gap_deg, .. } => hole_score(z, gap_deg),
        _ => 0.0,
    }
}

/// The index with the largest score (the first of equals), if any.
fn best_of(scores: impl Iterator<Item = (usize, f64)>) -> Option<(usize, f64)> {
    scores.fold(None, |b, (j, s)| match b {
        Some((_, bs)) if bs >= s => b,
        _ => Some((j, s)),
    })
}

/// How many of the grid's steps from a row the furthest open point may be
/// for a filling round to take the rest of the grid: holes then span at most
/// three points (8° on the default grid), finer than the residuals' structure
/// (lobes tens of degrees wide), so further rounds would only cross the grid
/// again and again for points that each sit beside a row. Measured on the
/// default fabric (`docs/adaptive.md`): the whole fill took 1.63 of the plain
/// sweep's time with 4, 1.79 with 2, 1.95 without the rule (before a sweep
/// without a budget took the rest at once); with 8, a budget of half the
/// time left the fit 1.65–1.73 u from the full grid's, against 0.91–1.30 u
/// with 4, and with 10 a third of the time left it 70 u away.
pub const REST_STEPS: f64 = 4.0;

/// χ² by which the second model must trail the best for the two to count as told apart (5σ).
const DECIDED_CHI2: f64 = 25.0;

/// A key of a point's orientation and incidence, for counting references.
fn key2(p: &Point) -> i64 {
    let (o, i, _) = p.key();
    // Orientations and incidences are within ±360 000 and 0–85 000 mdeg: no collision, and never
    // equal to a bare orientation key (which is below 10⁶ in magnitude).
    10_000_000 * (o + 1_000_000) + i + 1
}

/// The least distance between two of `plan`'s points ([`distance`]), degrees
/// (2 on the default grid); 0 for a grid of one point. Two points of one
/// orientation are at least their incidences' difference apart, and exactly
/// their views' at one incidence, so the least of those two kinds of
/// neighbours' differences is it, found by sorting rather than over all pairs.
fn grid_step(plan: &Plan) -> f64 {
    let mut keys: Vec<(i64, i64, i64)> = plan.steps.iter().map(|s| s.point.key()).collect();
    keys.sort_unstable();
    keys.dedup();
    let mut step = f64::INFINITY;
    // Neighbours in (orientation, incidence, view) order: views at one incidence.
    for w in keys.windows(2) {
        if w[0].0 == w[1].0 && w[0].1 == w[1].1 {
            step = step.min((w[1].2 - w[0].2) as f64 / 1000.0);
        }
    }
    // The incidences of each orientation, in order.
    let mut incs: Vec<(i64, i64)> = keys.iter().map(|k| (k.0, k.1)).collect();
    incs.dedup();
    for w in incs.windows(2) {
        if w[0].0 == w[1].0 {
            step = step.min((w[1].1 - w[0].1) as f64 / 1000.0);
        }
    }
    if step.is_finite() { step } else { 0.0 }
}

/// Distance between two points on the grid, degrees: incidence and view
/// apart, and another orientation as far as a quarter turn.
fn distance(a: &Point, b: &Point) -> f64 {
    let o = if (a.orientation - b.orientation).abs() < 1e-9 {
        0.0
    } else {
        90.0
    };
    ((a.inc - b.inc).powi(2) + (a.rcv - b.rcv).powi(2)).sqrt() + o
}

/// The row nearest `p` on the grid.
fn nearest<'o>(observed: &'o [Observation], p: &Point) -> Option<&'o Observation> {
    observed
        .iter()
        .min_by(|a, b| distance(&a.point, p).total_cmp(&distance(&b.point, p)))
}

/// What parameter `q` at `v` is judged against (see [`Assessment::rel_u`]).
fn judged_against(q: &crate::brdf::models::Param, v: f64) -> f64 {
    if q.name == "phi0_deg" {
        90.0
    } else if q.log {
        v.abs().max(q.lo)
    } else {
        v.abs().max(0.1 * (q.hi - q.lo))
    }
}

/// The inverse of an information matrix with a ridge of 1e-9 of its mean
/// diagonal: a direction the rows do not see gets a variance about 10⁹ times
/// the typical one (read as unidentified) instead of an infinite one, so the
/// design's updates stay finite.
fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    if n == 0 {
        return m.clone();
    }
    let ridge = 1e-9 * (m.trace() / n as f64).max(1e-300);
    let r = m + DMatrix::<f64>::identity(n, n) * ridge;
    r.clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| r.try_inverse())
        .unwrap_or_else(|| DMatrix::<f64>::identity(n, n) / ridge)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    use super::*;
    use crate::sweep::plan::AngleSet;
    use crate::units::sample_angles;

    const SILK: [f64; 8] = [0.5, 0.8, 1.5, 0.3, 0.05, 0.15, 0.35, 10.0];

    fn config(models: &[&str]) -> SweepConfig {
        let mut c = SweepConfig::default();
        c.adaptive.enabled = true;
        c.adaptive.models = models.iter().map(|m| m.to_string()).collect();
        c.adaptive.restarts = 2;
        c
    }

    /// Rows of `truth` at `points`, with relative noise `noise` in Y (each row's
    /// u_beta_rel the peak channel's noise that gives it).
    fn observe(m: &dyn Model, truth: &[f64], points: &[Point], noise: f64, seed: u64) -> Vec<Observation> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        points
            .iter()
            .map(|p| {
                let a = sample_angles(p.inc, p.rcv, 0.0, p.orientation);
                let (l, v) = sample_directions(p.inc, p.rcv, 0.0, p.orientation);
                let z: f64 = StandardNormal.sample(&mut rng);
                Observation {
                    point: *p,
                    angles: [a.theta_i, a.phi_i, a.theta_o, a.phi_o],
                    fr: m.eval(truth, l, v) * (1.0 + noise * z),
                    u_rel: noise / crate::color::Weights::new(Default::default()).y_noise_factor(),
                }
            })
            .collect()
    }

    /// The coarse pass of `ch` and rows of silk-ward at `truth` there.
    fn coarse_rows(ch: &Chooser, truth: &[f64], noise: f64, seed: u64) -> (Vec<Point>, Vec<Observation>) {
        let chosen = points(&ch.coarse());
        let observed = observe(any_model("silk-ward").unwrap(), truth, &chosen, noise, seed);
        (chosen, observed)
    }

    fn picks(r: &Round) -> Vec<Pick> {
        match &r.decision {
            Decision::Measure(p) => p.clone(),
            Decision::Stop(_) => vec![],
        }
    }

    fn points(r: &Round) -> Vec<Point> {
        picks(r).iter().map(|p| p.point).collect()
    }

    #[test]
    fn the_coarse_pass_spreads_incidences_and_views_over_every_orientation() {
        let c = config(&["silk-ward"]);
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let r = ch.coarse();
        let p = points(&r);
        assert_eq!(p.len(), 3 * 3 * 9);
        let incs: BTreeSet<i64> = p.iter().map(|p| p.inc as i64).collect();
        assert_eq!(incs, BTreeSet::from([0, 30, 60]));
        for o in [0.0, 45.0, 90.0] {
            let at0: Vec<f64> = p
                .iter()
                .filter(|q| q.orientation == o && q.inc == 0.0)
                .map(|q| q.rcv)
                .collect();
            assert_eq!(at0.len(), 9, "{o}");
            assert!(at0.contains(&-80.0) && at0.contains(&80.0), "{at0:?}");
        }
        // Every coarse point is a grid point.
        let grid: BTreeSet<_> = plan.steps.iter().map(|s| s.point.key()).collect();
        assert!(p.iter().all(|q| grid.contains(&q.key())));
    }

    #[test]
    fn each_pick_gains_what_the_log_determinant_of_the_information_gains() {
        let c = config(&["silk-ward"]);
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let m = any_model("silk-ward").unwrap();
        let (chosen, observed) = coarse_rows(&ch, &SILK, 0.003, 1);
        let best = ch.fit(m, &observed, 1).unwrap();
        let chosen_keys: BTreeSet<_> = chosen.iter().map(Point::key).collect();
        let cands = ch.candidates(&chosen_keys);
        let noise = |c: &Cand| nearest(&observed, &c.point).map_or(0.01, |o| o.u_rel);
        let mut batch = Batch::new(&ch, &cands, &[], &HOME);
        let got = ch.information(&best, &noise, 5, &mut batch);
        assert_eq!(got.len(), 5);
        // The information, row by row, as a plain sum; the gain of each pick is the
        // change of its log determinant.
        let row = |l: Vec3, v: Vec3, y: Option<f64>, u: f64| {
            let (_, g, s) = ch.residual_row(m, &best.params, &best.free, l, v, y, u);
            DVector::from_vec(g) / s
        };
        let mut info = DMatrix::<f64>::zeros(best.free.len(), best.free.len());
        for o in &observed {
            let g = row(o.directions().0, o.directions().1, Some(o.fr), o.u_rel);
            info += &g * g.transpose();
        }
        for p in &got {
            let c = cands.iter().find(|c| c.point == p.point).unwrap();
            let g = row(c.l, c.v, None, noise(c));
            let next = &info + &g * g.transpose();
            let want =
                next.clone().cholesky().unwrap().ln_determinant() - info.clone().cholesky().unwrap().ln_determinant();
            let Reason::Information { gain, model } = p.reason else {
                panic!("{:?}", p.reason)
            };
            assert_eq!(model, "silk-ward");
            assert!((gain - want).abs() <= 1e-6 * want.abs().max(1e-3), "{gain} vs {want}");
            info = next;
        }
    }

    #[test]
    fn a_model_that_fits_reaches_the_target_and_the_choice_depends_only_on_the_rounds_rows() {
        let c = config(&["silk-ward"]);
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let m = any_model("silk-ward").unwrap();
        let chosen = points(&ch.coarse());
        // Noisy enough that the coarse pass alone does not reach 2 %.
        let observed = observe(m, &SILK, &chosen, 0.05, 2);
        let r1 = ch.next(1, std::slice::from_ref(&chosen), &observed);
        assert!(r1.fits, "{:?}", r1.assessed);
        let batch = picks(&r1);
        assert_eq!(batch.len(), 24);
        assert!(batch.iter().all(|p| matches!(p.reason, Reason::Information { .. })));
        // Rows of points no round chose are ignored; the same rows give the same round.
        let mut extra = observed.clone();
        extra.extend(
            observe(m, &SILK, &[plan.steps[7].point], 0.05, 3)
                .into_iter()
                .filter(|o| !chosen.contains(&o.point)),
        );
        assert_eq!(ch.next(1, std::slice::from_ref(&chosen), &extra), r1);
        // Quiet rows over the whole grid: every parameter within the target.
        let all: Vec<Point> = plan.steps.iter().map(|s| s.point).collect();
        let quiet = observe(m, &SILK, &all, 0.001, 4);
        let r = ch.next(2, std::slice::from_ref(&all), &quiet);
        assert_eq!(r.decision, Decision::Stop(StopReason::Target), "{:?}", r.assessed);
        let (_, worst) = r.assessed[0].worst().unwrap();
        assert!(worst <= 0.02, "{worst}");
    }

    #[test]
    fn budgets_and_a_full_grid_stop_the_sweep() {
        let m = any_model("silk-ward").unwrap();
        let mut c = config(&["silk-ward"]);
        c.adaptive.target_rel_uncertainty = 1e-9;
        let plan = c.plan().unwrap();
        let coarse = points(&Chooser::new(&c, &plan).unwrap().coarse());
        let observed = observe(m, &SILK, &coarse, 0.01, 5);
        c.adaptive.max_points = coarse.len();
        let ch = Chooser::new(&c, &plan).unwrap();
        assert_eq!(
            ch.next(1, std::slice::from_ref(&coarse), &observed).decision,
            Decision::Stop(StopReason::Points)
        );
        c.adaptive.max_points = 0;
        c.adaptive.max_time_s = 60.0;
        let ch = Chooser::new(&c, &plan).unwrap();
        assert!(ch.estimate_s(std::slice::from_ref(&coarse)) > 60.0);
        assert_eq!(
            ch.next(1, std::slice::from_ref(&coarse), &observed).decision,
            Decision::Stop(StopReason::Time)
        );
        // A budget 20 s beyond the coarse pass: the batch is cut where it would pass it.
        c.adaptive.max_time_s = ch.estimate_s(std::slice::from_ref(&coarse)) + 20.0;
        let ch = Chooser::new(&c, &plan).unwrap();
        let cut = points(&ch.next(1, std::slice::from_ref(&coarse), &observed));
        assert!(!cut.is_empty() && cut.len() < 24, "{}", cut.len());
        assert!(ch.estimate_s(&[coarse.clone(), cut.clone()]) <= c.adaptive.max_time_s);
        // A point budget beyond the coarse pass cuts the last batch to what is left.
        c.adaptive.max_time_s = 0.0;
        c.adaptive.max_points = coarse.len() + 5;
        let ch = Chooser::new(&c, &plan).unwrap();
        assert_eq!(picks(&ch.next(1, std::slice::from_ref(&coarse), &observed)).len(), 5);
        // A grid the coarse pass covers whole.
        let mut small = config(&["silk-ward"]);
        small.adaptive.target_rel_uncertainty = 1e-9;
        small.geometry.incidence_deg = AngleSet::List(vec![20.0, 40.0]);
        small.geometry.view_deg = AngleSet::List(vec![-60.0, -30.0, 10.0, 30.0, 50.0, 70.0]);
        let plan = small.plan().unwrap();
        let ch = Chooser::new(&small, &plan).unwrap();
        let all = points(&ch.coarse());
        assert_eq!(all.len(), plan.steps.len());
        let observed = observe(m, &SILK, &all, 0.01, 6);
        assert_eq!(
            ch.next(1, std::slice::from_ref(&all), &observed).decision,
            Decision::Stop(StopReason::Grid)
        );
    }

    #[test]
    fn a_model_that_does_not_fit_fills_the_grid_beside_its_largest_residuals() {
        // Silk-ward rows fitted by Lambert: the lobe and the retro peak are misfits.
        // A time budget, so that the order of the fill matters.
        let mut c = config(&["lambert"]);
        c.adaptive.max_time_s = 3600.0;
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let (chosen, observed) = coarse_rows(&ch, &SILK, 0.003, 7);
        // Without a budget the sweep will measure the whole grid whatever the
        // order: the rest of it, in one pass, at once.
        let c0 = config(&["lambert"]);
        let ch0 = Chooser::new(&c0, &plan).unwrap();
        let r0 = ch0.next(1, std::slice::from_ref(&chosen), &observed);
        let rest = picks(&r0);
        assert_eq!(rest.len(), plan.steps.len() - chosen.len());
        assert!(
            rest.iter()
                .all(|p| matches!(p.reason, Reason::Rest { unbudgeted: true, .. }))
        );
        assert!(crate::session::adaptive::round(&r0).contains("no budget can stop the sweep"));
        let r = ch.next(1, std::slice::from_ref(&chosen), &observed);
        assert!(
            !r.fits && r.assessed[0].chi2_red > c.adaptive.misfit_chi2,
            "{:?}",
            r.assessed
        );
        let batch = picks(&r);
        assert_eq!(batch.len(), 24);
        let mut zs = Vec::new();
        for p in &batch {
            let Reason::Residual { z, gap_deg } = p.reason else {
                panic!("{:?}", p.reason)
            };
            assert!(gap_deg > 0.0);
            zs.push(z);
        }
        // The picks sit beside the larger residuals: their median above the rows' upper quartile.
        let lambert = ch.fit(any_model("lambert").unwrap(), &observed, 1).unwrap();
        let mut all_z: Vec<f64> = observed
            .iter()
            .map(|o| {
                let (l, v) = o.directions();
                let (r, _, s) = ch.residual_row(lambert.model, &lambert.params, &[], l, v, Some(o.fr), o.u_rel);
                (r / s).abs()
            })
            .collect();
        all_z.sort_by(f64::total_cmp);
        zs.sort_by(f64::total_cmp);
        let quartile = all_z[3 * all_z.len() / 4];
        assert!(zs[zs.len() / 2] >= quartile, "{zs:?} vs upper quartile {quartile}");
    }

    #[test]
    fn a_fill_that_has_covered_the_grid_takes_the_rest_of_it_in_one_round() {
        // Lambert on silk-ward rows at two of every three grid points: each open point is a
        // step from a row, so the round takes every one of them, as one pass, even
        // with a budget (one the rest fits in).
        let mut c = config(&["lambert"]);
        c.adaptive.max_time_s = 1e6;
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        assert_eq!(ch.step_deg, 2.0);
        // The least of the incidences' and the views' spacings, however uneven.
        let mut uneven = config(&["lambert"]);
        uneven.geometry.incidence_deg = AngleSet::List(vec![0.0, 30.0, 31.5]);
        uneven.geometry.view_deg = AngleSet::List(vec![-70.0, -10.0, 40.0, 70.0]);
        assert_eq!(grid_step(&uneven.plan().unwrap()), 1.5);
        uneven.geometry.incidence_deg = AngleSet::List(vec![0.0, 30.0]);
        assert_eq!(grid_step(&uneven.plan().unwrap()), 30.0);
        let grid: Vec<Point> = plan.steps.iter().map(|s| s.point).collect();
        let chosen: Vec<Point> = grid
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 3 != 0)
            .map(|(_, p)| *p)
            .collect();
        let observed = observe(any_model("silk-ward").unwrap(), &SILK, &chosen, 0.003, 9);
        let r = ch.next(1, std::slice::from_ref(&chosen), &observed);
        assert!(!r.fits, "{:?}", r.assessed);
        let batch = picks(&r);
        assert_eq!(batch.len(), grid.len() - chosen.len());
        for p in &batch {
            let Reason::Rest {
                gap_deg,
                unbudgeted: false,
                ..
            } = p.reason
            else {
                panic!("{:?}", p.reason)
            };
            assert!(gap_deg > 0.0 && gap_deg <= REST_STEPS * ch.step_deg, "{gap_deg}");
        }
        assert!(
            crate::session::adaptive::round(&r).contains("grid steps from a row: the rest of the grid in one pass")
        );
        // Ordered as one serpentine: each orientation's points together, incidences ascending.
        let keys: Vec<(i64, i64)> = batch.iter().map(|p| (p.point.key().0, p.point.key().1)).collect();
        let runs = keys.windows(2).filter(|w| w[0] != w[1]).count() + 1;
        assert_eq!(runs, 15, "{keys:?}");
        // With a point budget, the rest is cut to it.
        let mut c2 = config(&["lambert"]);
        c2.adaptive.max_points = chosen.len() + 10;
        let ch2 = Chooser::new(&c2, &plan).unwrap();
        assert_eq!(picks(&ch2.next(1, std::slice::from_ref(&chosen), &observed)).len(), 10);
        // With a time budget that holds a tenth of it, the rest keeps its best holes, wherever
        // they are (cut in measuring order, only the first orientation would keep any), and
        // ends within the budget.
        let so_far = ch.estimate_s(std::slice::from_ref(&chosen));
        let whole = ch.estimate_s(&[chosen.clone(), points(&r)]);
        let mut c3 = config(&["lambert"]);
        c3.adaptive.max_time_s = so_far + 0.1 * (whole - so_far);
        let ch3 = Chooser::new(&c3, &plan).unwrap();
        let cut = ch3.next(1, std::slice::from_ref(&chosen), &observed);
        let kept: BTreeSet<(i64, i64, i64)> = picks(&cut).iter().map(|p| p.point.key()).collect();
        let (inside, outside): (Vec<&Pick>, Vec<&Pick>) = batch.iter().partition(|p| kept.contains(&p.point.key()));
        let worst_kept = inside.iter().map(|p| rest_score(p)).fold(f64::INFINITY, f64::min);
        assert!(
            outside.iter().all(|p| rest_score(p) <= worst_kept),
            "a dropped hole outscores a kept one"
        );
        let cut = points(&cut);
        assert!(!cut.is_empty() && cut.len() < batch.len() / 4, "{}", cut.len());
        let orientations: BTreeSet<i64> = cut.iter().map(|p| p.key().0).collect();
        assert!(orientations.len() > 1, "{cut:?}");
        assert!(ch3.estimate_s(&[chosen.clone(), cut]) <= c3.adaptive.max_time_s);
    }

    #[test]
    fn two_models_not_yet_told_apart_share_the_batch_with_discrimination() {
        // Silk-ward rows with a faint retro term: ward-aniso nearly fits too.
        let c = config(&["silk-ward", "ward-aniso"]);
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let truth = [0.5, 1.0, 0.02, 0.3, 0.05, 0.15, 0.35, 10.0];
        let (chosen, observed) = coarse_rows(&ch, &truth, 0.02, 8);
        let r = ch.next(1, std::slice::from_ref(&chosen), &observed);
        assert!(r.fits, "{:?}", r.assessed);
        let batch = picks(&r);
        let disc = batch
            .iter()
            .filter(|p| matches!(p.reason, Reason::Discriminate { .. }))
            .count();
        assert_eq!(disc, 6, "{:?}", r.assessed);
        assert_eq!(batch.len(), 24);
    }

    #[test]
    fn a_batch_does_not_send_the_sample_stage_back_and_forth() {
        let c = config(&["silk-ward"]);
        let plan = c.plan().unwrap();
        let ch = Chooser::new(&c, &plan).unwrap();
        let (chosen, observed) = coarse_rows(&ch, &SILK, 0.05, 9);
        let batch = points(&ch.next(1, std::slice::from_ref(&chosen), &observed));
        // Serpentine: each orientation visited once.
        let turns = batch
            .windows(2)
            .filter(|w| w[0].orientation != w[1].orientation)
            .count();
        assert!(turns <= 2, "{turns} orientation changes in {batch:?}");
        // And it costs less time than the same number of points taken by gain alone would.
        let mut by_gain = c.clone();
        by_gain.timing.arm_speed_dps = 1e3;
        by_gain.timing.arm_accel_dps2 = 1e4;
        by_gain.timing.rot_speed_dps = 1e3;
        by_gain.timing.rot_accel_dps2 = 1e4;
        by_gain.timing.arm_settle_ms = 0.0;
        by_gain.timing.rot_settle_ms = 0.0;
        let plan2 = by_gain.plan().unwrap();
        let fast = Chooser::new(&by_gain, &plan2).unwrap();
        let blind = points(&fast.next(1, std::slice::from_ref(&chosen), &observed));
        let cost = |b: &[Point]| ch.estimate_s(&[chosen.clone(), b.to_vec()]);
        assert!(cost(&batch) < cost(&blind), "{} vs {}", cost(&batch), cost(&blind));
    }
}
