//! A geometry with the quantities the models share, computed once so a fit's
//! thousands of cost evaluations spend their time on the parameters alone.
//!
//! [`Model::eval`](super::models::Model::eval) is the plain transcription of
//! each formula; [`Model::eval_batch`](super::models::Model::eval_batch) is the
//! fast path over [`Geom`]s and is tested against it.

use super::{back, half};
use crate::units::Vec3;

/// One (L, V) pair and what the models derive from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geom {
    /// Direction to the source, sample frame.
    pub l: Vec3,
    /// Direction to the detector, sample frame.
    pub v: Vec3,
    /// Both above the horizon.
    pub above: bool,
    /// cos θi cos θo.
    pub lz_vz: f64,
    /// ln(cos θi cos θo).
    pub ln_lz_vz: f64,
    /// Slopes of the half vector, H·X / H·N and H·Y / H·N, sample frame.
    pub slope: (f64, f64),
    /// cos θh = H·N.
    pub nh: f64,
    /// ln(H·N).
    pub ln_nh: f64,
    /// V·H.
    pub vh: f64,
    /// ln max(0, R·V), R the mirror direction of L (−∞ when R·V ≤ 0).
    pub ln_rv: f64,
    /// tan²θb of the back vector.
    pub tan2_b: f64,
    /// (h·h)/(h·N)⁴ of the unnormalised h = L + V.
    pub gmd: f64,
    /// max(0, cos Δφ) sin α tan β of Oren–Nayar.
    pub oren: f64,
}

impl Geom {
    /// The quantities of one (L, V) pair.
    pub fn new(l: Vec3, v: Vec3) -> Geom {
        let h = half(l, v);
        let b = back(l, v);
        let hu = l.plus(v);
        let rv = -l.x * v.x - l.y * v.y + l.z * v.z;
        Geom {
            l,
            v,
            above: l.z > 0.0 && v.z > 0.0,
            lz_vz: l.z * v.z,
            ln_lz_vz: (l.z * v.z).ln(),
            slope: (h.x / h.z, h.y / h.z),
            nh: h.z,
            ln_nh: h.z.ln(),
            vh: v.dot(h),
            ln_rv: if rv > 0.0 { rv.ln() } else { f64::NEG_INFINITY },
            tan2_b: (1.0 - b.z * b.z).max(0.0) / (b.z * b.z),
            gmd: hu.dot(hu) / hu.z.powi(4),
            oren: (l.x * v.x + l.y * v.y).max(0.0) / l.z.max(v.z),
        }
    }
}
