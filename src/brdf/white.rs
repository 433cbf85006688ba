//! The white reference standard: pressed PTFE, radiance factor β_w(λ; θi, θv).

/// Pressed PTFE: β_w ≈ 0.975 at 380 nm rising to 0.99 at 780 nm, with a mild
/// angular term that lowers it by about 1 % toward 60°/60°.
///
/// Source: typical calibration certificates of sintered/pressed PTFE
/// standards (NIST SRM 2035-class); the exact numbers are the project's model,
/// shared by the simulator and, as the default calibration, by the host.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PtfeWhite {
    /// β_w at 380 nm, normal geometry.
    pub beta_380: f64,
    /// β_w at 780 nm, normal geometry.
    pub beta_780: f64,
    /// Relative loss per unit of (1 − cos θi cos θv).
    pub angular: f64,
}

impl Default for PtfeWhite {
    fn default() -> Self {
        PtfeWhite::DEFAULT
    }
}

impl PtfeWhite {
    /// The standard the simulator carries.
    pub const DEFAULT: PtfeWhite = PtfeWhite {
        beta_380: 0.975,
        beta_780: 0.990,
        angular: 0.02,
    };

    /// Radiance factor at wavelength `nm` for incidence `inc` and signed view `rcv` (degrees).
    pub fn beta(&self, nm: f64, inc: f64, rcv: f64) -> f64 {
        let f = ((nm - 380.0) / 400.0).clamp(0.0, 1.0);
        let spectral = self.beta_380 + (self.beta_780 - self.beta_380) * f;
        let c = inc.to_radians().cos() * rcv.to_radians().cos();
        spectral * (1.0 - self.angular * (1.0 - c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ptfe_is_near_unity_and_mildly_angular() {
        let w = PtfeWhite::DEFAULT;
        assert!((w.beta(380.0, 0.0, 0.0) - 0.975).abs() < 1e-12);
        assert!((w.beta(780.0, 0.0, 0.0) - 0.990).abs() < 1e-12);
        let oblique = w.beta(560.0, 60.0, 60.0);
        assert!(oblique < w.beta(560.0, 0.0, 0.0) && oblique > 0.96);
    }
}
