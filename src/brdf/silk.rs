//! `silk-ward`: the project's reconstruction of the seed thesis's modified Ward model.

use super::{Brdf, WardAniso, back, lambert};
use crate::units::Vec3;

/// `silk-ward`: a shaped diffuse term plus Ward's anisotropic lobe,
///
/// f = ρd/π · (k+1)/2 · (cos θi cos θo)^(k−1) · (1 + c_r exp(−tan²θb / w_r²)) + ward-aniso lobe.
///
/// Source: the 2012 thesis on plain-weave silk proposed a Ward variant whose
/// extra parameters shape the diffuse term; its exact form is lost, so this is
/// the reconstruction of `docs/models.md` §5. The Minnaert exponent k flattens or
/// darkens the diffuse lobe toward grazing; c_r and w_r set the strength and
/// width of the retro-reflection peak around the back vector B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SilkWard {
    /// Diffuse albedo ρd.
    pub rho_d: f64,
    /// Minnaert exponent k.
    pub k: f64,
    /// Retro-reflection strength c_r.
    pub c_r: f64,
    /// Retro-reflection width w_r.
    pub w_r: f64,
    /// The specular lobe (its `rho_d` is ignored).
    pub lobe: WardAniso,
}

impl SilkWard {
    /// The reference parameters of `docs/models.md` §5, also the simulator's default sample.
    pub const REFERENCE: SilkWard = SilkWard {
        rho_d: 0.5,
        k: 0.8,
        c_r: 1.5,
        w_r: 0.3,
        lobe: WardAniso {
            rho_d: 0.0,
            rho_s: 0.05,
            alpha_x: 0.15,
            alpha_y: 0.35,
            phi0_deg: 10.0,
        },
    };

    /// The shaped diffuse term alone, for diffuse albedo `rho_d`.
    pub fn diffuse(&self, rho_d: f64, l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        let b = back(l, v);
        let tan2 = (1.0 - b.z * b.z).max(0.0) / (b.z * b.z);
        lambert(rho_d)
            * (self.k + 1.0)
            * 0.5
            * (l.z * v.z).powf(self.k - 1.0)
            * (1.0 + self.c_r * (-tan2 / (self.w_r * self.w_r)).exp())
    }
}

impl Brdf for SilkWard {
    fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        self.diffuse(self.rho_d, l, v) + self.lobe.lobe(l, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::reference::{GEOMETRIES, assert_rel, dirs};

    #[test]
    fn silk_ward_matches_the_reference_values() {
        let want = [0.2506282949, 0.3405817221, 0.3578274961, 0.1661739104];
        for (g, w) in GEOMETRIES.into_iter().zip(want) {
            let (l, v) = dirs(g);
            assert_rel(SilkWard::REFERENCE.eval(l, v), w);
        }
    }

    #[test]
    fn silk_ward_is_reciprocal() {
        for g in GEOMETRIES {
            let (l, v) = dirs(g);
            assert_rel(SilkWard::REFERENCE.eval(v, l), SilkWard::REFERENCE.eval(l, v));
        }
    }
}
