//! Colorimetry: tristimulus values by CIE 15 summation, and CIELAB.
//!
//! Layer 1: pure arithmetic on the spectrometer's grid (380–780 nm every
//! 10 nm) with the CIE tables of `data/cie/` embedded at build time. Plain
//! 10 nm summation with k = 100 / Σ S ȳ Δλ, so a perfect white has Y = 100.
//! β above 1 gives Y above 100 and L* above 100: reported, never clamped.

mod tables;

use serde::{Deserialize, Serialize};

/// Spectrometer grid: first wavelength, step and count.
pub const GRID: (f64, f64, usize) = (380.0, 10.0, 41);

/// CIE illuminants available for tristimulus weighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Illuminant {
    /// Average daylight, 6504 K (`d65` is read too: names are read in any case).
    #[serde(alias = "d65")]
    D65,
    /// Incandescent (tungsten), 2856 K.
    #[serde(alias = "a")]
    A,
}

/// CIE standard observers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Observer {
    /// CIE 1931 2°.
    #[serde(rename = "2")]
    Deg2,
    /// CIE 1964 10°.
    #[serde(rename = "10")]
    Deg10,
}

/// Which illuminant and observer the colour values use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Colorimetry {
    /// Illuminant.
    pub illuminant: Illuminant,
    /// Observer.
    pub observer: Observer,
}

impl Default for Colorimetry {
    /// D65 and the CIE 1964 10° observer.
    fn default() -> Self {
        Colorimetry {
            illuminant: Illuminant::D65,
            observer: Observer::Deg10,
        }
    }
}

impl std::fmt::Display for Colorimetry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = match self.illuminant {
            Illuminant::D65 => "D65",
            Illuminant::A => "A",
        };
        let o = match self.observer {
            Observer::Deg2 => "2°",
            Observer::Deg10 => "10°",
        };
        write!(f, "{i}/{o}")
    }
}

impl std::str::FromStr for Colorimetry {
    type Err = String;

    /// Reads the form [`Display`](std::fmt::Display) writes (`D65/10°`), with or without the degree sign.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (i, o) = s
            .trim()
            .split_once('/')
            .ok_or(format!("{s:?} is not illuminant/observer"))?;
        let illuminant = match i.trim() {
            "D65" => Illuminant::D65,
            "A" => Illuminant::A,
            _ => return Err(format!("unknown illuminant {i:?}; the illuminants are D65, A")),
        };
        let observer = match o.trim().trim_end_matches('°') {
            "2" => Observer::Deg2,
            "10" => Observer::Deg10,
            _ => return Err(format!("unknown observer {o:?}; the observers are 2°, 10°")),
        };
        Ok(Colorimetry { illuminant, observer })
    }
}

/// Tristimulus values (Y = 100 for the perfect white).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Xyz {
    /// X
    pub x: f64,
    /// Y
    pub y: f64,
    /// Z
    pub z: f64,
}

/// CIELAB coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lab {
    /// L*
    pub l: f64,
    /// a*
    pub a: f64,
    /// b*
    pub b: f64,
}

/// Summation weights S(λ)·x̄(λ)·k etc. on the spectrometer grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    wx: Vec<f64>,
    wy: Vec<f64>,
    wz: Vec<f64>,
    /// The perfect white's tristimulus values.
    pub white: Xyz,
}

impl Weights {
    /// The weights of `c` on the 380–780 nm, 10 nm grid.
    pub fn new(c: Colorimetry) -> Weights {
        let t = tables::get(c);
        let (first, step, n) = GRID;
        let at = |nm: f64| {
            t.iter()
                .find(|r| (r[0] - nm).abs() < 1e-9)
                .copied()
                .unwrap_or([nm, 0.0, 0.0, 0.0, 0.0])
        };
        let rows: Vec<[f64; 5]> = (0..n).map(|i| at(first + step * i as f64)).collect();
        let k = 100.0 / rows.iter().map(|r| r[1] * r[3]).sum::<f64>();
        let wx: Vec<f64> = rows.iter().map(|r| k * r[1] * r[2]).collect();
        let wy: Vec<f64> = rows.iter().map(|r| k * r[1] * r[3]).collect();
        let wz: Vec<f64> = rows.iter().map(|r| k * r[1] * r[4]).collect();
        let white = Xyz {
            x: wx.iter().sum(),
            y: wy.iter().sum(),
            z: wz.iter().sum(),
        };
        Weights { wx, wy, wz, white }
    }

    /// The relative standard uncertainty of Y over that of one channel, when
    /// every channel has the same relative noise and channels are independent:
    /// √(Σ ȳ²)/Σ ȳ of the weights (about 1/4 for D65/10°).
    pub fn y_noise_factor(&self) -> f64 {
        let sum: f64 = self.wy.iter().sum();
        self.wy.iter().map(|w| w * w).sum::<f64>().sqrt() / sum
    }

    /// XYZ of a radiance-factor spectrum on the grid (41 values).
    pub fn xyz(&self, beta: &[f64]) -> Xyz {
        let dot = |w: &[f64]| w.iter().zip(beta).map(|(a, b)| a * b).sum::<f64>();
        Xyz {
            x: dot(&self.wx),
            y: dot(&self.wy),
            z: dot(&self.wz),
        }
    }

    /// CIELAB of `xyz` relative to this white.
    pub fn lab(&self, xyz: Xyz) -> Lab {
        lab(xyz, self.white)
    }
}

/// CIELAB of `xyz` relative to the white `white`.
pub fn lab(xyz: Xyz, white: Xyz) -> Lab {
    let f = |t: f64| {
        let d: f64 = 6.0 / 29.0;
        if t > d.powi(3) {
            t.cbrt()
        } else {
            t / (3.0 * d * d) + 4.0 / 29.0
        }
    };
    let (fx, fy, fz) = (f(xyz.x / white.x), f(xyz.y / white.y), f(xyz.z / white.z));
    Lab {
        l: 116.0 * fy - 16.0,
        a: 500.0 * (fx - fy),
        b: 200.0 * (fy - fz),
    }
}

/// The CIEDE2000 colour difference ΔE00 of two CIELAB colours (Sharma, Wu and Dalal
/// 2005), computed by the `deltae` crate in single precision, ample for a difference.
pub fn delta_e00(a: Lab, b: Lab) -> f64 {
    let lab = |c: Lab| deltae::LabValue {
        l: c.l as f32,
        a: c.a as f32,
        b: c.b as f32,
    };
    f64::from(*deltae::DeltaE::new(lab(a), lab(b), deltae::DEMethod::DE2000).value())
}

/// The matrix of [`linear_srgb`]: XYZ (D65, white Y = 1) to linear sRGB, IEC 61966-2-1
/// as rounded to four decimals.
const XYZ_TO_SRGB: [[f64; 3]; 3] = [
    [3.2406, -1.5372, -0.4986],
    [-0.9689, 1.8758, 0.0415],
    [0.0557, -0.2040, 1.0570],
];

/// Linear sRGB of XYZ (D65, white Y = 1), IEC 61966-2-1.
pub fn linear_srgb(xyz: [f64; 3]) -> [f64; 3] {
    XYZ_TO_SRGB.map(|row| row[0] * xyz[0] + row[1] * xyz[1] + row[2] * xyz[2])
}

/// The inverse of [`linear_srgb`]: linear sRGB to XYZ (D65, white Y = 1), the exact
/// inverse of its rounded matrix, so XYZ → sRGB → XYZ gives back what it was given.
pub fn srgb_to_xyz() -> [[f64; 3]; 3] {
    let m = XYZ_TO_SRGB;
    let c = |r: usize, k: usize| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        m[r1][k1] * m[r2][k2] - m[r1][k2] * m[r2][k1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    // The inverse is the transposed cofactor matrix over the determinant.
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| c(j, i) / det))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_to_xyz_inverts_linear_srgb_and_maps_white_to_d65() {
        let m = srgb_to_xyz();
        let xyz = [0.3, 0.5, 0.2];
        let rgb = linear_srgb(xyz);
        let back = m.map(|r| r[0] * rgb[0] + r[1] * rgb[1] + r[2] * rgb[2]);
        for (a, b) in back.iter().zip(xyz) {
            assert!((a - b).abs() < 1e-14, "{back:?}");
        }
        let white = m.map(|r| r[0] + r[1] + r[2]);
        assert!((white[0] - 0.9505).abs() < 1e-3 && (white[1] - 1.0).abs() < 1e-3 && (white[2] - 1.089).abs() < 1e-3);
    }

    #[test]
    fn colorimetry_reads_back_what_it_writes() {
        for c in [
            Colorimetry::default(),
            Colorimetry {
                illuminant: Illuminant::A,
                observer: Observer::Deg2,
            },
        ] {
            assert_eq!(c.to_string().parse::<Colorimetry>(), Ok(c));
        }
        assert!("F2/10".parse::<Colorimetry>().is_err_and(|e| e.contains("D65, A")));
    }

    #[test]
    fn delta_e00_matches_sharmas_test_pairs() {
        // Pairs 1, 7, 17 and 25 of Sharma, Wu and Dalal (2005), table 1.
        let pairs = [
            ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
            ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
            ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
            ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
        ];
        for ((l1, a1, b1), (l2, a2, b2), want) in pairs {
            let got = delta_e00(Lab { l: l1, a: a1, b: b1 }, Lab { l: l2, a: a2, b: b2 });
            assert!((got - want).abs() < 1e-3, "{got} vs {want}");
        }
    }

    fn close(a: Xyz, b: [f64; 3]) {
        let d = [(a.x - b[0]).abs(), (a.y - b[1]).abs(), (a.z - b[2]).abs()];
        assert!(d.iter().all(|v| *v < 0.1), "{a:?} vs {b:?}");
    }

    #[test]
    fn flat_and_ramp_spectra_match_the_cie_reference_values() {
        let d65_10 = Weights::new(Colorimetry::default());
        close(d65_10.xyz(&[1.0; 41]), [94.8250, 100.0, 107.3807]);
        close(d65_10.xyz(&[0.18; 41]), [17.0685, 18.0, 19.3285]);
        let ramp: Vec<f64> = (0..41).map(|i| 0.2 + 0.6 * i as f64 / 40.0).collect();
        close(d65_10.xyz(&ramp), [45.0470, 45.6664, 33.1478]);
        let d65_2 = Weights::new(Colorimetry {
            illuminant: Illuminant::D65,
            observer: Observer::Deg2,
        });
        close(d65_2.xyz(&[1.0; 41]), [95.0174, 100.0, 108.8128]);
    }

    #[test]
    fn bright_specular_values_are_reported_not_clamped() {
        let w = Weights::new(Colorimetry::default());
        let lab = w.lab(w.xyz(&[3.0; 41]));
        assert!((lab.l - 151.30).abs() < 0.01, "{lab:?}");
        assert!(lab.a.abs() < 1e-9 && lab.b.abs() < 1e-9);
    }

    #[test]
    fn illuminant_a_white_is_warm() {
        let w = Weights::new(Colorimetry {
            illuminant: Illuminant::A,
            observer: Observer::Deg10,
        });
        assert!((w.white.y - 100.0).abs() < 1e-9);
        assert!(w.white.x > w.white.z * 2.0, "{:?}", w.white);
    }
}
