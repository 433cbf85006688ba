//! The rendered preview: a sphere covered with the fabric, lit by a point light
//! beside the camera, so a person sees whether sheen and retro-reflection look right.
//!
//! Orthographic camera on +z; the warp runs along the sphere's "latitude"
//! (the image's x axis projected onto the surface). Each pixel's value is
//! π f_r cos θi: the radiance factor times the cosine, so a white Lambertian
//! facing the light is 1. Colour is the sample's mean measured chromaticity.

use std::path::Path;

use anyhow::{Result, anyhow};

use super::data::{Point, SessionData};
use crate::units::Vec3;

/// Pixels per panel side.
pub const PANEL: u32 = 256;

/// Direction to the light, camera frame: above and to the left of the camera.
pub fn light() -> Vec3 {
    Vec3::new(-0.35, 0.45, 0.82).normalized()
}

/// The sample-frame (L, V) at pixel (`x`, `y`) of a panel, or None off the sphere.
pub fn pixel_geometry(x: u32, y: u32) -> Option<(Vec3, Vec3)> {
    let u = (f64::from(x) + 0.5) / f64::from(PANEL) * 2.0 - 1.0;
    let v = 1.0 - (f64::from(y) + 0.5) / f64::from(PANEL) * 2.0;
    let r2 = u * u + v * v;
    if r2 >= 0.98 {
        return None;
    }
    let n = Vec3::new(u, v, (1.0 - r2).sqrt());
    // Warp: the image x axis, made tangent to the surface.
    let t = Vec3::new(1.0 - n.x * n.x, -n.x * n.y, -n.x * n.z).normalized();
    let b = Vec3::new(n.y * t.z - n.z * t.y, n.z * t.x - n.x * t.z, n.x * t.y - n.y * t.x);
    let local = |d: Vec3| Vec3::new(d.dot(t), d.dot(b), d.dot(n));
    Some((local(light()), local(Vec3::new(0.0, 0.0, 1.0))))
}

/// π f_r cos θi at a geometry, from any f_r.
pub fn shade(fr: f64, l: Vec3) -> f64 {
    std::f64::consts::PI * fr * l.z.max(0.0)
}

pub use crate::color::linear_srgb;

/// sRGB (0–255) of luminance factor `y` (1 = white) with chromaticity ratios X/Y and Z/Y.
pub fn srgb(y: f64, x_over_y: f64, z_over_y: f64) -> [u8; 3] {
    linear_srgb([y * x_over_y, y, y * z_over_y]).map(|c| {
        let c = c.clamp(0.0, 1.0);
        let g = if c <= 0.003_130_8 {
            12.92 * c
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        };
        (g * 255.0).round() as u8
    })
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

/// The measured f_r nearest to a geometry: the orientation nearest its plane of
/// incidence's angle to the warp, then the nearest measured incidence and signed view.
pub fn nearest_measured(points: &[Point], l: Vec3, v: Vec3) -> f64 {
    let (ti, pi) = l.to_polar_deg();
    let (to, po) = v.to_polar_deg();
    // Folded angle between the plane of incidence and the warp, 0–90°.
    let psi = {
        let a = pi.rem_euclid(180.0);
        if a > 90.0 { 180.0 - a } else { a }
    };
    // Specular side (V across the normal from L) is positive, as the plan's signed view.
    let dphi = (po - pi).rem_euclid(360.0);
    let rcv = if (90.0..=270.0).contains(&dphi) { to } else { -to };
    let best_o = points
        .iter()
        .map(|p| p.orientation)
        .min_by(|a, b| (a - psi).abs().total_cmp(&(b - psi).abs()));
    points
        .iter()
        .filter(|p| Some(p.orientation) == best_o && p.fr.is_finite())
        .min_by(|a, b| {
            let d = |p: &Point| (p.inc - ti).powi(2) + (p.rcv - rcv).powi(2);
            d(a).total_cmp(&d(b))
        })
        .map_or(0.0, |p| p.fr)
}

/// One panel of the preview: a name and the f_r it shows.
pub type Panel<'a> = (String, Box<dyn Fn(Vec3, Vec3) -> f64 + 'a>);

/// Renders `panels` side by side into `path`, with the sample's colour; returns the image.
pub fn write_preview(
    data: &SessionData,
    white: [f64; 3],
    panels: &[Panel<'_>],
    path: &Path,
) -> Result<image::RgbImage> {
    let (xr, zr) = chromaticity(&data.points, white);
    let w = PANEL * panels.len().max(1) as u32;
    let mut img = image::RgbImage::from_pixel(w, PANEL, image::Rgb([34, 34, 38]));
    for (k, (_, f)) in panels.iter().enumerate() {
        for y in 0..PANEL {
            for x in 0..PANEL {
                if let Some((l, v)) = pixel_geometry(x, y) {
                    let c = srgb(shade(f(l, v), l), xr, zr);
                    img.put_pixel(k as u32 * PANEL + x, y, image::Rgb(c));
                }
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
    fn the_sphere_centre_sees_the_light_at_its_own_angle() {
        let (l, v) = pixel_geometry(PANEL / 2, PANEL / 2).unwrap();
        assert!(
            (v.z - 1.0).abs() < 1e-4 && (l.z - light().z).abs() < 1e-2,
            "{l:?} {v:?}"
        );
        assert!(pixel_geometry(0, 0).is_none());
    }

    #[test]
    fn white_is_white_and_black_is_black() {
        assert_eq!(srgb(1.0, 0.9505, 1.089), [255, 255, 255]);
        assert_eq!(srgb(0.0, 0.9505, 1.089), [0, 0, 0]);
    }
}
