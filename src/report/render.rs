//! What the render and the swatches share: sRGB encoding, the sample's mean
//! chromaticity, the ACES tone curve, and the measured f_r interpolated at any
//! geometry in the sample frame ([`Measured`]).

use super::data::Point;
use crate::units::Vec3;

pub use crate::color::linear_srgb;

/// sRGB (0–255) of luminance factor `y` (1 = white) with chromaticity ratios X/Y and Z/Y.
pub fn srgb(y: f64, x_over_y: f64, z_over_y: f64) -> [u8; 3] {
    linear_srgb([y * x_over_y, y, y * z_over_y]).map(encode)
}

/// The sRGB transfer function of a linear channel, clamped to [0, 1], as 0–255.
pub fn encode(c: f64) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let g = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (g * 255.0).round() as u8
}

/// The sample's mean chromaticity as X/Y and Z/Y, adapted from the session's white
/// `white` (its colorimetry) to the display's D65 white by scaling each channel.
pub fn chromaticity(points: &[Point], white: [f64; 3]) -> (f64, f64) {
    let (mut x, mut y, mut z) = (0.0, 0.0, 0.0);
    for p in points.iter().filter(|p| p.xyz.iter().all(|v| v.is_finite())) {
        x += p.xyz[0];
        y += p.xyz[1];
        z += p.xyz[2];
    }
    if y <= 0.0 {
        return (0.9505, 1.089);
    }
    (
        (x / y) / (white[0] / white[1]) * 0.9505,
        (z / y) / (white[2] / white[1]) * 1.089,
    )
}

/// The measured f_r at any geometry, interpolated in the sample frame: a
/// geometry is read as the plane of incidence's angle ψ to the warp (folded
/// into 0–90°), the incidence θi and the signed view θv (see [`Measured::eval`]), and the rows are interpolated linearly in θv
/// along each measured incidence, then in θi between the two nearest
/// incidences, then in ψ between the two nearest orientations; beyond the
/// measured ranges the nearest edge holds.
pub struct Measured {
    /// Per orientation ascending, its incidences ascending.
    grids: Vec<(f64, Vec<Row>)>,
}

/// One incidence of one orientation: θi and its (θv, f_r) by θv.
type Row = (f64, Vec<(f64, f64)>);

/// The two neighbours of `x` among sorted `keys` and the weight of the second.
fn bracket(keys: &[f64], x: f64) -> Option<(usize, usize, f64)> {
    match keys {
        [] => None,
        [_] => Some((0, 0, 0.0)),
        _ => {
            let i = keys.partition_point(|k| *k < x).clamp(1, keys.len() - 1);
            let (a, b) = (keys[i - 1], keys[i]);
            let w = if b > a {
                ((x - a) / (b - a)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            Some((i - 1, i, w))
        }
    }
}

impl Measured {
    /// The table of `points` (rows with a finite f_r).
    pub fn new(points: &[Point]) -> Measured {
        let mut rows: Vec<(f64, f64, f64, f64)> = points
            .iter()
            .filter(|p| p.fr.is_finite())
            .map(|p| (p.orientation, p.inc.round(), p.rcv, p.fr))
            .collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.total_cmp(&b.2)));
        let mut grids: Vec<(f64, Vec<Row>)> = Vec::new();
        for (o, inc, rcv, fr) in rows {
            if grids.last().is_none_or(|g| g.0 != o) {
                grids.push((o, Vec::new()));
            }
            let Some(g) = grids.last_mut() else { continue };
            if g.1.last().is_none_or(|r| r.0 != inc) {
                g.1.push((inc, Vec::new()));
            }
            if let Some(r) = g.1.last_mut() {
                r.1.push((rcv, fr));
            }
        }
        Measured { grids }
    }

    /// f_r at (ψ, θi, θv), degrees; 0 without data.
    pub fn at(&self, psi: f64, inc: f64, rcv: f64) -> f64 {
        let keys: Vec<f64> = self.grids.iter().map(|g| g.0).collect();
        let Some((a, b, w)) = bracket(&keys, psi) else {
            return 0.0;
        };
        let one = |rows: &[Row]| {
            let incs: Vec<f64> = rows.iter().map(|r| r.0).collect();
            let Some((i, j, u)) = bracket(&incs, inc) else {
                return 0.0;
            };
            let along = |row: &[(f64, f64)]| {
                let views: Vec<f64> = row.iter().map(|p| p.0).collect();
                bracket(&views, rcv).map_or(0.0, |(m, n, t)| row[m].1 * (1.0 - t) + row[n].1 * t)
            };
            along(&rows[i].1) * (1.0 - u) + along(&rows[j].1) * u
        };
        one(&self.grids[a].1) * (1.0 - w) + one(&self.grids[b].1) * w
    }

    /// f_r at the sample-frame directions (`l`, `v`): θv is the view's angle
    /// projected onto the plane of incidence (positive on the specular side), which
    /// is the signed view of an in-plane geometry and continuous off the plane.
    pub fn eval(&self, l: Vec3, v: Vec3) -> f64 {
        let (ti, pi) = l.to_polar_deg();
        // Folded angle between the plane of incidence and the warp, 0–90°.
        let psi = {
            let a = pi.rem_euclid(180.0);
            if a > 90.0 { 180.0 - a } else { a }
        };
        let h = l.x.hypot(l.y);
        let (ex, ey) = if h > 1e-9 { (-l.x / h, -l.y / h) } else { (1.0, 0.0) };
        let rcv = (v.x * ex + v.y * ey).atan2(v.z).to_degrees();
        self.at(psi, ti, rcv)
    }
}

/// Narkowicz's fit of the ACES filmic tone curve, for linear values ≥ 0:
/// x(2.51x + 0.03) / (x(2.43x + 0.59) + 0.14), clamped to [0, 1]. Highlights
/// roll off towards white instead of clipping each channel (which shifts hue).
pub fn aces(x: f64) -> f64 {
    let x = x.max(0.0);
    (x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tone_curve_is_narkowiczs_aces_fit() {
        for x in [0.0, 0.05, 0.18, 0.5, 1.0, 2.0, 8.0] {
            let want: f64 = x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14);
            assert!((aces(x) - want.min(1.0)).abs() < 1e-15, "{x}");
        }
        assert!(aces(0.18) < aces(0.5) && aces(0.5) < aces(2.0) && aces(100.0) <= 1.0);
    }

    #[test]
    fn measured_values_are_interpolated_between_incidences_views_and_orientations() {
        let p = |orientation: f64, inc: f64, rcv: f64, fr: f64| Point {
            orientation,
            inc,
            rcv,
            fr,
            u_rel: 0.0,
            xyz: [0.0; 3],
            geometry: [0.0; 4],
            flagged: false,
            aspecular: 0.0,
            lab: [0.0; 3],
        };
        let points = [
            p(0.0, 0.0, 0.0, 1.0),
            p(0.0, 0.0, 10.0, 2.0),
            p(0.0, 20.0, 0.0, 3.0),
            p(0.0, 20.0, 10.0, 4.0),
            p(90.0, 0.0, 0.0, 5.0),
            p(90.0, 0.0, 10.0, 6.0),
            p(90.0, 20.0, 0.0, 7.0),
            p(90.0, 20.0, 10.0, 8.0),
        ];
        let m = Measured::new(&points);
        assert_eq!(m.at(0.0, 0.0, 5.0), 1.5);
        assert_eq!(m.at(0.0, 10.0, 5.0), 2.5);
        assert_eq!(m.at(45.0, 10.0, 5.0), 4.5);
        // Beyond the measured ranges the edge holds.
        assert_eq!(m.at(0.0, 40.0, 30.0), 4.0);
        assert_eq!(Measured::new(&[]).at(0.0, 0.0, 0.0), 0.0);
    }

    #[test]
    fn white_is_white_and_black_is_black() {
        assert_eq!(srgb(1.0, 0.9505, 1.089), [255, 255, 255]);
        assert_eq!(srgb(0.0, 0.9505, 1.089), [0, 0, 0]);
    }
}
