//! What a sweep reports as it goes: references, measured points, notes, the end.
//!
//! Layer 1: plain data. The runner emits these into a [`Sink`]; the session
//! writer, the progress display and (later) the fitter consume them.

use crate::color::{Lab, Xyz};
use crate::protocol::command::Pose;
use crate::units::SampleAngles;

/// Quality flags of a measured point (the `flags` column, `;`-separated).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Flag {
    /// Saturated even after auto-ranging: β is a lower bound.
    Sat,
    /// Peak above 90 % of full scale.
    NearSat,
    /// Within 2° of the occlusion limit.
    OcclNear,
    /// θi or θv beyond 75°.
    Grazing,
    /// Measured while the lamp was still warming.
    Warmup,
    /// The instrument called the dark stale.
    DarkStale,
    /// The white was re-measured and the lamp's drift corrected.
    DriftCorr,
}

impl Flag {
    /// Every flag.
    pub const ALL: [Flag; 7] = [
        Flag::Sat,
        Flag::NearSat,
        Flag::OcclNear,
        Flag::Grazing,
        Flag::Warmup,
        Flag::DarkStale,
        Flag::DriftCorr,
    ];

    /// The flag a CSV word names.
    pub fn from_word(w: &str) -> Option<Flag> {
        Flag::ALL.into_iter().find(|f| f.word() == w)
    }

    /// The word in the CSV.
    pub fn word(self) -> &'static str {
        match self {
            Flag::Sat => "SAT",
            Flag::NearSat => "NEARSAT",
            Flag::OcclNear => "OCCL_NEAR",
            Flag::Grazing => "GRAZING",
            Flag::Warmup => "WARMUP",
            Flag::DarkStale => "DARK_STALE",
            Flag::DriftCorr => "DRIFT_CORR",
        }
    }
}

/// What a raw scan was of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScanKind {
    /// Shutter closed.
    Dark,
    /// The white standard.
    White,
    /// The sample.
    #[default]
    Sample,
}

impl ScanKind {
    /// The word in `raw.csv`.
    pub fn word(self) -> &'static str {
        match self {
            ScanKind::Dark => "dark",
            ScanKind::White => "white",
            ScanKind::Sample => "sample",
        }
    }
}

/// What a spectrum's values are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpectrumUnit {
    /// Raw detector counts (dark not subtracted), proportional to gain and integration time.
    #[default]
    Counts,
    /// Spectral radiance, W·sr⁻¹·m⁻²·nm⁻¹ (a spectroradiometer: dark subtracted, per unit time).
    Radiance,
}

/// One raw scan, as fetched.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawScan {
    /// Reference id (darks and whites) or the point's `seq` (samples).
    pub id: u64,
    /// What it was of.
    pub kind: ScanKind,
    /// Seconds on the instrument clock since the session started.
    pub t_s: f64,
    /// Read-back pose.
    pub pose: Pose,
    /// Integration time, ms.
    pub int_ms: u32,
    /// Averages.
    pub avg: u32,
    /// Gain range.
    pub range: u8,
    /// Detector temperature, °C.
    pub temp_c: f64,
    /// Counts per channel (whole numbers for a counting detector).
    pub counts: Vec<f64>,
    /// What the counts are.
    pub unit: SpectrumUnit,
}

/// One measured geometry with everything computed from it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Measurement {
    /// Row number, from 1, never reused in a session.
    pub seq: u64,
    /// Seconds on the instrument clock since the session started.
    pub t_s: f64,
    /// Nominal sample orientation ψ, degrees.
    pub orientation: f64,
    /// Read-back pose.
    pub pose: Pose,
    /// Sample-frame angles of the read-back pose.
    pub angles: SampleAngles,
    /// Aspecular angle θi − θv, degrees.
    pub aspecular: f64,
    /// Source–detector separation, degrees.
    pub phase: f64,
    /// Integration time, ms.
    pub int_ms: u32,
    /// Averages.
    pub avg: u32,
    /// Gain range.
    pub range: u8,
    /// Detector temperature, °C.
    pub temp_c: f64,
    /// Dark used.
    pub dark_id: u64,
    /// White used.
    pub white_id: u64,
    /// Quality flags.
    pub flags: Vec<Flag>,
    /// Radiance factor per channel, 380–780 nm.
    pub beta: Vec<f64>,
    /// Relative standard uncertainty of β at the luminance peak (counting noise).
    pub u_beta_rel: f64,
    /// Tristimulus values.
    pub xyz: Xyz,
    /// CIELAB.
    pub lab: Lab,
    /// BRDF from Y: (Y/100)/π, sr⁻¹.
    pub brdf_y: f64,
}

/// Everything a sweep reports.
#[derive(Debug, Clone, PartialEq)]
pub enum SweepEvent {
    /// The sweep starts (or resumes) with this many points to go out of the plan's total.
    Started {
        /// Points in the plan.
        total: usize,
        /// Points still to measure.
        remaining: usize,
    },
    /// A dark or white reference was taken.
    Reference(RawScan),
    /// A point was measured.
    Point {
        /// Its raw sample scan.
        raw: RawScan,
        /// What was computed from it.
        m: Box<Measurement>,
    },
    /// Something the user should know (warm-up, reset recovered, drift).
    Note(String),
    /// The runner is waiting for the lamp to warm up; this many seconds are left.
    Warmup {
        /// Seconds of warm-up the instrument says are left.
        left_s: f64,
    },
    /// The runner has seen a stop request (Ctrl-C): it parks the instrument and ends the run.
    StopRequested,
    /// The sweep ended before the end of the plan; the session can be resumed.
    Stopped {
        /// Why.
        reason: String,
    },
    /// An adaptive sweep's round: the fits it judged by and what it chose.
    Round(Box<super::adaptive::Round>),
    /// Every point of the plan is measured (of an adaptive sweep: it stopped for a reason of its own).
    Finished {
        /// Points measured in this run.
        measured: usize,
    },
}

/// Where a sweep's events go.
pub trait Sink {
    /// Takes one event; an error stops the sweep (e.g. the disk is full).
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError>;
}

/// A sink that could not take an event.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {source}")]
pub struct SinkError {
    /// What it was doing.
    pub what: String,
    /// The I/O error.
    pub source: std::io::Error,
}

/// A sink that keeps every event in memory (tests, the in-process fitter).
#[derive(Debug, Default)]
pub struct Collect(pub Vec<SweepEvent>);

impl Sink for Collect {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        self.0.push(event.clone());
        Ok(())
    }
}

/// A sink that may be absent: events go to it when there is one.
impl<S: Sink> Sink for Option<S> {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        self.as_mut().map_or(Ok(()), |s| s.emit(event))
    }
}

/// Sends every event to two sinks in turn.
pub struct Tee<'a, A: ?Sized, B: ?Sized>(pub &'a mut A, pub &'a mut B);

impl<A: Sink + ?Sized, B: Sink + ?Sized> Sink for Tee<'_, A, B> {
    fn emit(&mut self, event: &SweepEvent) -> Result<(), SinkError> {
        self.0.emit(event)?;
        self.1.emit(event)
    }
}
