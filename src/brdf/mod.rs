//! BRDF models in the project's one convention: f_r in sr⁻¹, no cosine factor.
//!
//! Layer 0: pure functions of sample-frame unit vectors L (to the source) and
//! V (to the detector), N = +z, X = warp. Never touches I/O, clocks or
//! randomness, so the simulator and the fitter evaluate the same numbers.

pub mod cloth;
pub mod cone;
pub mod geom;
pub mod gradient;
pub mod lanes;
pub mod models;
pub mod silk;
pub mod ward;
pub mod white;

pub use geom::Geom;
pub use silk::SilkWard;
pub use ward::WardAniso;
pub use white::PtfeWhite;

use crate::units::Vec3;

/// A reflectance model.
pub trait Brdf {
    /// f_r(L, V) in sr⁻¹ for sample-frame unit vectors; 0 below the horizon.
    fn eval(&self, l: Vec3, v: Vec3) -> f64;
}

/// Half vector of two unit directions.
pub fn half(l: Vec3, v: Vec3) -> Vec3 {
    l.plus(v).normalized()
}

/// Back vector B = normalize(L + V̄), V̄ = V mirrored through the normal; B = N at retro-reflection.
pub fn back(l: Vec3, v: Vec3) -> Vec3 {
    l.plus(Vec3::new(-v.x, -v.y, v.z)).normalized()
}

/// `ρ/π`: the Lambertian term.
pub fn lambert(rho: f64) -> f64 {
    rho / std::f64::consts::PI
}

#[cfg(test)]
pub(crate) mod reference {
    //! The reference geometries of `docs/models.md` §4.
    use crate::units::Vec3;

    /// (θi, φi, θo, φo) in degrees: G1..G4.
    pub const GEOMETRIES: [[f64; 4]; 4] = [
        [0.0, 0.0, 30.0, 180.0],
        [60.0, 0.0, 60.0, 180.0],
        [60.0, 0.0, 40.0, 0.0],
        [45.0, 0.0, 30.0, 90.0],
    ];

    pub fn dirs(g: [f64; 4]) -> (Vec3, Vec3) {
        (Vec3::from_polar_deg(g[0], g[1]), Vec3::from_polar_deg(g[2], g[3]))
    }

    pub fn assert_rel(got: f64, want: f64) {
        let rel = if want == 0.0 {
            got.abs()
        } else {
            ((got - want) / want).abs()
        };
        assert!(rel < 1e-9, "got {got:e}, want {want:e} (rel {rel:e})");
    }
}
