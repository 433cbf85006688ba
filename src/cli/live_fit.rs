//! Fitting while a sweep (live or replayed) runs, and pacing a replay's events.
//!
//! [`LiveFit`] is a sink: it hands each measured point to a worker thread,
//! which fits every orientation the thesis's way (isotropic variants, that
//! orientation alone) as soon as the next orientation begins (or the stream
//! ends), so the sweep is never held up and the first results are on screen long before the last
//! orientation is measured. [`Paced`] delivers a replay's events at the pace
//! they were recorded, sped up by a factor.

use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Result;

use crate::fit::run::{Fitted, Mode, fit_all};
use crate::fit::{Dataset, Row};
use crate::sweep::event::{Sink, SinkError, SweepEvent};

/// The fit of one orientation, made while the sweep went on.
pub struct Interim {
    /// The orientation, degrees.
    pub orientation: f64,
    /// Points it was fitted to.
    pub points: usize,
    /// The fits, best first.
    pub fits: Vec<Fitted>,
}

impl Interim {
    /// One line: the orientation, its points, and each model's objective, best first.
    pub fn line(&self) -> String {
        let ranked: Vec<String> = self
            .fits
            .iter()
            .map(|f| format!("{} {:.3e}", f.fit.model, f.fit.metrics.log))
            .collect();
        format!(
            "ψ {:.0}° measured, fitted on {} points: {}",
            self.orientation,
            self.points,
            ranked.join(", ")
        )
    }
}

/// A sink that fits each orientation on a worker thread as soon as the next one begins.
pub struct LiveFit {
    tx: Option<mpsc::Sender<Row>>,
    worker: Option<JoinHandle<Vec<Interim>>>,
}

impl LiveFit {
    /// Starts the worker for `models` (checked now); `report` is called with each interim result.
    pub fn start(models: &str, report: impl Fn(&Interim) + Send + 'static) -> Result<LiveFit> {
        // Fail on a bad model list before the sweep starts, not at its first orientation.
        crate::fit::run::chosen(models)?;
        let models = models.to_string();
        let (tx, rx) = mpsc::channel::<Row>();
        let worker = std::thread::spawn(move || {
            let mut done = Vec::new();
            let mut current: Vec<Row> = Vec::new();
            let mut fit_current = |rows: &mut Vec<Row>| {
                let Some(orientation) = rows.first().map(|r| r.orientation) else {
                    return;
                };
                let data = Dataset::from_rows(rows.drain(..), 80.0);
                let points = data.samples.len();
                if let Ok(mut fits) = fit_all(&data, &models, Mode::PerOrientation, 1) {
                    fits.sort_by(|a, b| crate::fit::ga::order(a.fit.metrics.log, b.fit.metrics.log));
                    let interim = Interim {
                        orientation,
                        points,
                        fits,
                    };
                    report(&interim);
                    done.push(interim);
                }
            };
            for row in rx {
                if current.first().is_some_and(|r| r.orientation != row.orientation) {
                    fit_current(&mut current);
                }
                current.push(row);
            }
            fit_current(&mut current);
            done
        });
        Ok(LiveFit {
            tx: Some(tx),
            worker: Some(worker),
        })
    }

    /// A live fit of `models` (none without), each result printed through `printer`.
    pub fn printing(models: Option<&str>, printer: &super::sweep::Printer) -> Result<Option<LiveFit>> {
        let Some(models) = models else {
            return Ok(None);
        };
        let p = printer.clone();
        Ok(Some(LiveFit::start(models, move |i: &Interim| p.line(&i.line()))?))
    }

    /// Ends the stream, fits the last orientation, and returns every interim result.
    pub fn finish(mut self) -> Vec<Interim> {
        self.tx = None;
        self.worker.take().and_then(|w| w.join().ok()).unwrap_or_default()
    }
}

impl Sink for LiveFit {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        if let (Some(row), Some(tx)) = (crate::dataset::row_of(event), &self.tx) {
            // A worker that has gone (it only stops with the stream) loses nothing of the sweep.
            let _ = tx.send(row);
        }
        Ok(())
    }
}

/// The clock a [`Paced`] sink waits on; a test's clock advances when it sleeps.
pub trait Clock {
    /// Now.
    fn now(&mut self) -> Duration;
    /// Waits `d`.
    fn sleep(&mut self, d: Duration);
}

/// The wall clock.
pub struct Wall(Instant);

impl Wall {
    /// A wall clock counted from now.
    pub fn new() -> Wall {
        Wall(Instant::now())
    }
}

impl Default for Wall {
    fn default() -> Self {
        Wall::new()
    }
}

impl Clock for Wall {
    fn now(&mut self) -> Duration {
        self.0.elapsed()
    }
    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// Forwards events to `inner`, each measured point no sooner than its recorded
/// instrument time divided by `speed` after the first.
pub struct Paced<'a, C: Clock> {
    inner: &'a mut dyn Sink,
    speed: f64,
    clock: C,
    /// Instrument time and clock time of the first point.
    origin: Option<(f64, Duration)>,
}

impl<'a, C: Clock> Paced<'a, C> {
    /// Paces events into `inner` at `speed` times the recorded pace.
    pub fn new(inner: &'a mut dyn Sink, speed: f64, clock: C) -> Self {
        Paced {
            inner,
            speed,
            clock,
            origin: None,
        }
    }
}

impl<C: Clock> Sink for Paced<'_, C> {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        if let SweepEvent::Point { m, .. } = event {
            let now = self.clock.now();
            let (t0, c0) = *self.origin.get_or_insert((m.t_s, now));
            let due = c0 + Duration::from_secs_f64(((m.t_s - t0) / self.speed).max(0.0));
            if due > now {
                self.clock.sleep(due - now);
            }
        }
        self.inner.emit(event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::event::Collect;

    /// A clock that only moves when slept on.
    struct Fake(Duration);
    impl Clock for Fake {
        fn now(&mut self) -> Duration {
            self.0
        }
        fn sleep(&mut self, d: Duration) {
            self.0 += d;
        }
    }

    fn point(t_s: f64) -> SweepEvent {
        SweepEvent::Point {
            raw: Default::default(),
            m: Box::new(crate::sweep::event::Measurement {
                t_s,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn paced_points_arrive_at_the_recorded_pace_divided_by_the_speed() {
        let mut out = Collect::default();
        let mut paced = Paced::new(&mut out, 10.0, Fake(Duration::from_secs(100)));
        for t in [50.0, 51.0, 61.0, 61.5] {
            paced.emit(&point(t)).unwrap();
        }
        paced.emit(&SweepEvent::Note("not paced".into())).unwrap();
        // 11.5 s of instrument time at 10×: 1.15 s after the first point.
        assert_eq!(paced.clock.0, Duration::from_secs(100) + Duration::from_secs_f64(1.15));
        assert_eq!(out.0.len(), 5);
    }

    /// A point of a grey Lambertian surface (f_r = 0.2/π) at orientation `o`.
    fn grey(o: f64, theta_o: f64) -> SweepEvent {
        let brdf_y = 0.2 / std::f64::consts::PI;
        SweepEvent::Point {
            raw: Default::default(),
            m: Box::new(crate::sweep::event::Measurement {
                orientation: o,
                angles: crate::units::SampleAngles {
                    theta_i: 30.0,
                    phi_i: 0.0,
                    theta_o,
                    phi_o: 180.0,
                },
                brdf_y,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn an_orientation_is_fitted_as_soon_as_the_next_one_begins() {
        let (tx, rx) = mpsc::channel();
        let mut live = LiveFit::start("lambert", move |i: &Interim| {
            let _ = tx.send((i.orientation, i.points, i.fits[0].fit.params[0]));
        })
        .unwrap();
        for t in [0.0, 10.0, 20.0, 30.0] {
            live.emit(&grey(0.0, t)).unwrap();
        }
        live.emit(&grey(90.0, 0.0)).unwrap();
        // The stream is still open: the result for ψ 0° must come while the sweep goes on.
        let (o, n, rho) = rx.recv_timeout(Duration::from_secs(120)).unwrap();
        assert_eq!((o, n), (0.0, 4));
        assert!((rho - 0.2).abs() < 1e-6, "{rho}");
        live.emit(&grey(90.0, 10.0)).unwrap();
        let all = live.finish();
        assert_eq!(all.len(), 2);
        assert_eq!((all[1].orientation, all[1].points), (90.0, 2));
        assert!(all[1].line().starts_with("ψ 90° measured, fitted on 2 points: lambert"));
    }

    #[test]
    fn a_bad_model_list_is_refused_before_the_sweep_starts() {
        assert!(LiveFit::start("ward", |_: &Interim| {}).is_err());
    }
}
