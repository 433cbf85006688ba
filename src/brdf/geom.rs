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

/// Which of a [`Geom`]'s derived quantities a model's batched evaluation reads:
/// a data set too large to keep its geometry computes only these on each pass.
/// `l`, `v` and `above` are always there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Needs(u16);

impl Needs {
    /// Nothing beyond the directions.
    pub const NONE: Needs = Needs(0);
    /// [`Geom::lz_vz`].
    pub const LZ_VZ: Needs = Needs(1);
    /// [`Geom::ln_lz_vz`].
    pub const LN_LZ_VZ: Needs = Needs(1 << 1);
    /// [`Geom::slope`].
    pub const SLOPE: Needs = Needs(1 << 2);
    /// [`Geom::nh`].
    pub const NH: Needs = Needs(1 << 3);
    /// [`Geom::ln_nh`].
    pub const LN_NH: Needs = Needs(1 << 4);
    /// [`Geom::vh`].
    pub const VH: Needs = Needs(1 << 5);
    /// [`Geom::ln_rv`].
    pub const LN_RV: Needs = Needs(1 << 6);
    /// [`Geom::tan2_b`].
    pub const TAN2_B: Needs = Needs(1 << 7);
    /// [`Geom::gmd`].
    pub const GMD: Needs = Needs(1 << 8);
    /// [`Geom::oren`].
    pub const OREN: Needs = Needs(1 << 9);
    /// Every quantity.
    pub const ALL: Needs = Needs((1 << 10) - 1);

    /// Both sets.
    pub const fn and(self, o: Needs) -> Needs {
        Needs(self.0 | o.0)
    }

    /// True if any of `o` is needed.
    pub const fn any(self, o: Needs) -> bool {
        self.0 & o.0 != 0
    }
}

impl Geom {
    /// The quantities of one (L, V) pair.
    pub fn new(l: Vec3, v: Vec3) -> Geom {
        Geom::with(l, v, Needs::ALL)
    }

    /// The quantities `needs` names of one (L, V) pair (the others are 0), each
    /// computed exactly as [`Geom::new`] computes it.
    #[inline]
    pub fn with(l: Vec3, v: Vec3, needs: Needs) -> Geom {
        let mut g = Geom::ZERO;
        g.set(l, v, needs);
        g
    }

    /// Every quantity 0, the directions along the normal's opposite (below the horizon).
    pub const ZERO: Geom = Geom {
        l: Vec3::new(0.0, 0.0, 0.0),
        v: Vec3::new(0.0, 0.0, 0.0),
        above: false,
        lz_vz: 0.0,
        ln_lz_vz: 0.0,
        slope: (0.0, 0.0),
        nh: 0.0,
        ln_nh: 0.0,
        vh: 0.0,
        ln_rv: 0.0,
        tan2_b: 0.0,
        gmd: 0.0,
        oren: 0.0,
    };

    /// Makes this the pair (`l`, `v`) as far as `needs` goes, in place: the other
    /// quantities keep what they held, which a model that needs only `needs` never reads.
    /// Filling a buffer in place spares a batch the copy of each pair's terms.
    #[inline]
    pub fn set(&mut self, l: Vec3, v: Vec3, needs: Needs) {
        self.l = l;
        self.v = v;
        self.above = l.z > 0.0 && v.z > 0.0;
        if needs.any(Needs::LZ_VZ) {
            self.lz_vz = l.z * v.z;
        }
        if needs.any(Needs::LN_LZ_VZ) {
            self.ln_lz_vz = (l.z * v.z).ln();
        }
        if needs.any(Needs::SLOPE.and(Needs::NH).and(Needs::LN_NH).and(Needs::VH)) {
            let h = half(l, v);
            self.slope = (h.x / h.z, h.y / h.z);
            self.nh = h.z;
            if needs.any(Needs::LN_NH) {
                self.ln_nh = h.z.ln();
            }
            self.vh = v.dot(h);
        }
        if needs.any(Needs::LN_RV) {
            let rv = -l.x * v.x - l.y * v.y + l.z * v.z;
            self.ln_rv = if rv > 0.0 { rv.ln() } else { f64::NEG_INFINITY };
        }
        if needs.any(Needs::TAN2_B) {
            let b = back(l, v);
            self.tan2_b = (1.0 - b.z * b.z).max(0.0) / (b.z * b.z);
        }
        if needs.any(Needs::GMD) {
            let hu = l.plus(v);
            self.gmd = hu.dot(hu) / hu.z.powi(4);
        }
        if needs.any(Needs::OREN) {
            self.oren = (l.x * v.x + l.y * v.y).max(0.0) / l.z.max(v.z);
        }
    }
}
