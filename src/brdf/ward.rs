//! Ward's anisotropic specular lobe (Ward 1992), the specular part of `ward-aniso` and `silk-ward`.

use super::{Brdf, half, lambert};
use crate::units::Vec3;

/// `ward-aniso`: ρd/π + ρs exp(−[(H·X/αx)² + (H·Y/αy)²]/(H·N)²) / (4π αx αy √(cos θi cos θo)),
/// with the yarn frame X = (cos φ0, sin φ0, 0) in the sample frame.
///
/// Source: G. J. Ward, "Measuring and modeling anisotropic reflection",
/// SIGGRAPH 1992. The √(cos θi cos θo) normalisation loses energy at oblique
/// incidence (albedo ≈ 0.49 at 60° for α = 0.1), which is why a fit to
/// oblique data inflates ρs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WardAniso {
    /// Diffuse albedo ρd.
    pub rho_d: f64,
    /// Specular albedo ρs.
    pub rho_s: f64,
    /// Lobe width along the yarn axis X.
    pub alpha_x: f64,
    /// Lobe width across it.
    pub alpha_y: f64,
    /// Yarn-axis offset φ0, degrees.
    pub phi0_deg: f64,
}

impl WardAniso {
    /// The specular lobe alone (no diffuse term).
    pub fn lobe(&self, l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        let h = half(l, v);
        let (s, c) = self.phi0_deg.to_radians().sin_cos();
        let hx = h.x * c + h.y * s;
        let hy = -h.x * s + h.y * c;
        let e = ((hx / self.alpha_x).powi(2) + (hy / self.alpha_y).powi(2)) / (h.z * h.z);
        self.rho_s * (-e).exp() / (4.0 * std::f64::consts::PI * self.alpha_x * self.alpha_y * (l.z * v.z).sqrt())
    }
}

impl WardAniso {
    /// The lobe plus a Lambert term ρd/π (0 below the horizon).
    pub fn eval_lobe(&self, l: Vec3, v: Vec3, rho_d: f64) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        lambert(rho_d) + self.lobe(l, v)
    }
}

impl Brdf for WardAniso {
    fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        if l.z <= 0.0 || v.z <= 0.0 {
            return 0.0;
        }
        lambert(self.rho_d) + self.lobe(l, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brdf::reference::{GEOMETRIES, assert_rel, dirs};

    #[test]
    fn ward_aniso_matches_the_reference_values() {
        let m = WardAniso {
            rho_d: 0.0,
            rho_s: 1.0,
            alpha_x: 0.1,
            alpha_y: 0.3,
            phi0_deg: 0.0,
        };
        let want = [0.002171748221, 5.30516477, 8.917164418e-62, 1.854200774e-09];
        for (g, w) in GEOMETRIES.into_iter().zip(want) {
            let (l, v) = dirs(g);
            assert_rel(m.eval(l, v), w);
        }
    }
}
