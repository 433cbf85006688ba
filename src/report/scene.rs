//! The render: a cushion of the fabric, folded, seen from above, lit by a key
//! light and a procedural sky, tone-mapped with ACES filmic, so a person sees
//! whether the sheen and the retro-reflection look like silk.
//!
//! The cloth is a height field over the image (a cushion's bulge and a few
//! folds); each pixel's shading frame has the warp along the image's x axis,
//! turned by ψ about the normal for the rotation series. A pixel's luminance is
//! Σ f_r(l, v) E cos θ over the lights above its surface, split where the model
//! allows into a body (coloured with the sample's mean chromaticity) and a
//! specular part (neutral: the illuminant's colour); the sky lights the body,
//! the key light both (a few sky samples would draw a narrow lobe as contours).
//! The sky's term is evaluated every [`SKY_STEP`] pixels and interpolated
//! between, so a slow model (the cloth models) renders in a fraction of a second. A ±4 % checker at the
//! threads' scale in the body shows the weave's direction; the BRDF is the
//! fit's, unchanged.

use std::path::Path;

use anyhow::{Result, anyhow};
use rayon::prelude::*;

use super::data::FitRecord;
use super::render::{aces, encode, linear_srgb};
use crate::units::Vec3;

/// Pixels per panel side.
pub const SIZE: u32 = 200;
/// Threads across the cloth, for the weave's checker.
pub const THREADS: f64 = 40.0;

/// The cloth's height at (x, y) in [−1, 1]²: a cushion's bulge and folds.
pub fn height(x: f64, y: f64) -> f64 {
    0.22 * (1.0 - x * x) * (1.0 - y * y) + 0.05 * (7.0 * x + 2.0 * (3.0 * y).sin()).sin()
}

/// The cloth-plane coordinates of pixel (`px`, `py`), None off the cloth.
pub fn position(px: u32, py: u32) -> Option<(f64, f64)> {
    let s = f64::from(SIZE);
    let (x, y) = (
        (f64::from(px) + 0.5) / s * 2.0 - 1.0,
        1.0 - (f64::from(py) + 0.5) / s * 2.0,
    );
    // A rounded square, its corners cut.
    (x.abs().powi(6) + y.abs().powi(6) < 0.85_f64.powi(6)).then_some((x, y))
}

/// The shading frame (t, b, n) at pixel (`px`, `py`), world coordinates (z up,
/// towards the camera), the warp t turned by `psi_deg` about n; None off the cloth.
pub fn frame(px: u32, py: u32, psi_deg: f64) -> Option<(Vec3, Vec3, Vec3)> {
    let (x, y) = position(px, py)?;
    let e = 1e-4;
    let hx = (height(x + e, y) - height(x - e, y)) / (2.0 * e);
    let hy = (height(x, y + e) - height(x, y - e)) / (2.0 * e);
    let n = Vec3::new(-hx, -hy, 1.0).normalized();
    let t0 = Vec3::new(1.0 - n.x * n.x, -n.x * n.y, -n.x * n.z).normalized();
    let b0 = Vec3::new(
        n.y * t0.z - n.z * t0.y,
        n.z * t0.x - n.x * t0.z,
        n.x * t0.y - n.y * t0.x,
    );
    let (s, c) = psi_deg.to_radians().sin_cos();
    let t = Vec3::new(c * t0.x + s * b0.x, c * t0.y + s * b0.y, c * t0.z + s * b0.z);
    let b = Vec3::new(n.y * t.z - n.z * t.y, n.z * t.x - n.x * t.z, n.x * t.y - n.y * t.x);
    Some((t, b, n))
}

/// The lights: world direction and irradiance (radiance × solid angle for the
/// sky's samples). The key light comes from the upper left at 42° elevation;
/// the sky is 16 samples, two rings of eight, brighter towards the zenith (it
/// lights only the body, which varies slowly over the sky).
pub fn lights() -> &'static [(Vec3, f64)] {
    static LIGHTS: std::sync::LazyLock<Vec<(Vec3, f64)>> = std::sync::LazyLock::new(make_lights);
    &LIGHTS
}

/// The lights of [`lights`], computed once.
fn make_lights() -> Vec<(Vec3, f64)> {
    let mut v = vec![(Vec3::new(-0.55, 0.5, 0.67).normalized(), 3.0)];
    for (ring, theta) in [15.0f64, 45.0, 75.0].into_iter().enumerate() {
        let band =
            ((theta - 15.0).to_radians().cos() - (theta + 15.0).to_radians().cos()) * 2.0 * std::f64::consts::PI / 8.0;
        let radiance = 0.5 * (0.3 + 0.7 * theta.to_radians().cos());
        for k in 0..8 {
            let phi = 45.0 * f64::from(k) + 22.5 * ring as f64;
            v.push((Vec3::from_polar_deg(theta, phi), radiance * band));
        }
    }
    v
}

/// f_r split into (body, specular) for a batch of sample-frame (L, V).
pub type Split<'a> = Box<dyn Fn(&[(Vec3, Vec3)]) -> Vec<(f64, f64)> + Sync + 'a>;

/// The split of a fitted model: its specular albedo (`rho_s` or `ks`) set to
/// zero gives the body, the rest is the specular part; a model without one is all body.
pub fn split_of(f: &FitRecord) -> Split<'_> {
    let spec = f
        .model
        .params()
        .iter()
        .position(|q| q.name == "rho_s" || q.name == "ks");
    Box::new(move |pairs: &[(Vec3, Vec3)]| {
        let all = crate::brdf::models::eval_pairs(f.model, &f.params, pairs.iter().copied());
        match spec {
            Some(i) => {
                let mut p = f.params.clone();
                p[i] = 0.0;
                let body = crate::brdf::models::eval_pairs(f.model, &p, pairs.iter().copied());
                body.iter().zip(&all).map(|(b, a)| (*b, (a - b).max(0.0))).collect()
            }
            None => all.into_iter().map(|a| (a, 0.0)).collect(),
        }
    })
}

/// The sample-frame directions of world direction `d` in frame (t, b, n).
pub fn local(d: Vec3, (t, b, n): (Vec3, Vec3, Vec3)) -> Vec3 {
    Vec3::new(d.dot(t), d.dot(b), d.dot(n))
}

/// The weave's checker at pixel (`px`, `py`) for orientation `psi_deg`: 1 ± 0.04.
pub fn weave(px: u32, py: u32, psi_deg: f64) -> f64 {
    let Some((x, y)) = position(px, py) else { return 1.0 };
    let (s, c) = psi_deg.to_radians().sin_cos();
    let (u, v) = (c * x + s * y, -s * x + c * y);
    let cell = (u * THREADS / 2.0).floor() as i64 + (v * THREADS / 2.0).floor() as i64;
    if cell.rem_euclid(2) == 0 { 1.04 } else { 0.96 }
}

/// sRGB of a pixel's body and specular luminance: the body in the sample's
/// chromaticity (X/Y, Z/Y), the specular part in D65's, through [`aces`].
pub fn colour(body: f64, spec: f64, xr: f64, zr: f64) -> [u8; 3] {
    let xyz = [body * xr + spec * 0.9505, body + spec, body * zr + spec * 1.089];
    linear_srgb(xyz).map(|c| encode(aces(c)))
}

/// The key light's (body, specular) at pixel (`px`, `py`) of a panel at
/// `psi_deg`: f_r E cos θ, 0 where the light is below the surface; None off the cloth.
pub fn key_term(split: &Split<'_>, px: u32, py: u32, psi_deg: f64) -> Option<(f64, f64)> {
    let fr = frame(px, py, psi_deg)?;
    let v = local(Vec3::new(0.0, 0.0, 1.0), fr);
    let Some((d, e)) = lights().first().copied() else {
        return Some((0.0, 0.0));
    };
    let l = local(d, fr);
    if l.z <= 0.0 {
        return Some((0.0, 0.0));
    }
    let f = split(&[(l, v)]);
    Some(f.first().map_or((0.0, 0.0), |(b, s)| (b * e * l.z, s * e * l.z)))
}

/// The sky's light on the body at pixel (`px`, `py`): Σ f_body E cos θ over the
/// sky's samples above the surface; None off the cloth. The specular part sees
/// the key light alone: the sky's few samples would draw a narrow lobe as contours.
pub fn sky_term(split: &Split<'_>, px: u32, py: u32, psi_deg: f64) -> Option<f64> {
    let fr = frame(px, py, psi_deg)?;
    let v = local(Vec3::new(0.0, 0.0, 1.0), fr);
    let lit: Vec<(Vec3, f64)> = lights()
        .iter()
        .skip(1)
        .map(|(d, e)| (local(*d, fr), *e))
        .filter(|(l, _)| l.z > 0.0)
        .collect();
    let pairs: Vec<(Vec3, Vec3)> = lit.iter().map(|(l, _)| (*l, v)).collect();
    Some(split(&pairs).iter().zip(&lit).map(|((b, _), (l, e))| b * e * l.z).sum())
}

/// (body, specular) luminance at pixel (`px`, `py`) of a panel at `psi_deg`,
/// None off the cloth: the key light's and the sky's terms, the body times the weave.
pub fn shade(split: &Split<'_>, px: u32, py: u32, psi_deg: f64) -> Option<(f64, f64)> {
    let (kb, ks) = key_term(split, px, py, psi_deg)?;
    let sky = sky_term(split, px, py, psi_deg)?;
    Some(((kb + sky) * weave(px, py, psi_deg), ks))
}

/// Pixels between the nodes where the sky's term is evaluated; between them it
/// is interpolated bilinearly (it follows the slowly turning normal), at them it is exact.
pub const SKY_STEP: u32 = 4;

/// One panel: its name, the split BRDF it shows, and the orientation ψ of the cloth's warp.
pub type Panel<'a> = (String, Split<'a>, f64);

/// Renders `panels` side by side into `path` on a dark ground; returns the image.
pub fn write(panels: &[Panel<'_>], chroma: (f64, f64), path: &Path) -> Result<image::RgbImage> {
    let (xr, zr) = chroma;
    let w = SIZE * panels.len().max(1) as u32;
    let mut img = image::RgbImage::from_pixel(w, SIZE, image::Rgb([34, 34, 38]));
    let nodes = SIZE / SKY_STEP + 1;
    for (k, (_, split, psi)) in panels.iter().enumerate() {
        let sky: Vec<Option<f64>> = (0..nodes * nodes)
            .into_par_iter()
            .map(|n| sky_term(split, (n % nodes) * SKY_STEP, (n / nodes) * SKY_STEP, *psi))
            .collect();
        let rows: Vec<Vec<(u32, [u8; 3])>> = (0..SIZE)
            .into_par_iter()
            .map(|y| {
                (0..SIZE)
                    .filter_map(|x| {
                        let (kb, ks) = key_term(split, x, y, *psi)?;
                        let (i, j) = (x / SKY_STEP, y / SKY_STEP);
                        let (fx, fy) = (
                            f64::from(x % SKY_STEP) / f64::from(SKY_STEP),
                            f64::from(y % SKY_STEP) / f64::from(SKY_STEP),
                        );
                        let at = |a: u32, b: u32| {
                            sky.get((b.min(nodes - 1) * nodes + a.min(nodes - 1)) as usize)
                                .copied()
                                .flatten()
                        };
                        let corners = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
                        let sky = match corners {
                            [Some(a), Some(b), Some(c), Some(d)] => {
                                (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy
                            }
                            // Near the cloth's edge a node is off it: the sky's term exactly.
                            _ => sky_term(split, x, y, *psi)?,
                        };
                        Some((x, colour((kb + sky) * weave(x, y, *psi), ks, xr, zr)))
                    })
                    .collect()
            })
            .collect();
        for (y, row) in rows.into_iter().enumerate() {
            for (x, c) in row {
                img.put_pixel(k as u32 * SIZE + x, y as u32, image::Rgb(c));
            }
        }
    }
    img.save(path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_is_orthonormal_with_the_warp_turned_by_psi() {
        let (t, b, n) = frame(120, 120, 0.0).unwrap();
        for (a, c) in [(t, b), (t, n), (b, n)] {
            assert!(a.dot(c).abs() < 1e-12);
        }
        assert!(t.x > 0.9, "{t:?}");
        let (t90, _, n90) = frame(120, 120, 90.0).unwrap();
        assert!((n90.dot(n) - 1.0).abs() < 1e-12 && t90.dot(t).abs() < 1e-12);
        assert!(frame(0, 0, 0.0).is_none());
    }

    #[test]
    fn a_white_lambertian_facing_up_is_lit_to_about_one() {
        let lambert: Split<'_> =
            Box::new(|p: &[(Vec3, Vec3)]| p.iter().map(|_| (1.0 / std::f64::consts::PI, 0.0)).collect());
        let e: f64 = lights().iter().map(|(d, e)| e * d.z.max(0.0)).sum::<f64>() / std::f64::consts::PI;
        assert!((0.8..1.3).contains(&e), "{e}");
        let (b, s) = shade(&lambert, 120, 120, 0.0).unwrap();
        assert!(s == 0.0 && b > 0.5 && b < 1.5, "{b}");
    }
}
