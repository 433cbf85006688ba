//! The finite cones an instrument sees through: the source's divergence and the
//! detector's acceptance (`docs/cloth.md` §4), integrated by a fixed 7-point disc
//! rule each. The simulator measures through them; the fitter's uncertainty
//! budget uses them to size the effect of fitting a point model.

use crate::units::Vec3;

/// The 7-point rule for the mean over a disc (degree 3 exact): the centre with
/// weight 1/4 and six points at √(2/3) of the radius with weight 1/8.
const DISC: [(f64, f64, f64); 7] = {
    const R: f64 = 0.816_496_580_927_726; // √(2/3)
    const C: f64 = 0.5; // cos 60°
    const S: f64 = 0.866_025_403_784_438_6; // sin 60°
    [
        (0.0, 0.0, 0.25),
        (R, 0.0, 0.125),
        (R * C, R * S, 0.125),
        (-R * C, R * S, 0.125),
        (-R, 0.0, 0.125),
        (-R * C, -R * S, 0.125),
        (R * C, -R * S, 0.125),
    ]
};

/// One quadrature point of a cone: the sine and cosine of its angle from the
/// nominal direction, its azimuth's cosine and sine, and its weight.
type Offset = (f64, f64, f64, f64, f64);

/// The cones the source and the detector see, as quadrature offsets.
#[derive(Debug, Clone)]
pub struct Cones {
    /// Source offsets.
    source: Vec<Offset>,
    /// Detector offsets, alike.
    detector: Vec<Offset>,
}

impl Cones {
    /// The cones of a source of half-angle `divergence_deg` and a detector of
    /// half-angle `aperture_deg` (0: a single direction).
    pub fn new(divergence_deg: f64, aperture_deg: f64) -> Cones {
        let cone = |half: f64| -> Vec<Offset> {
            if half <= 0.0 {
                let (sa, ca) = 0f64.sin_cos();
                return vec![(sa, ca, 1.0, 0.0, 1.0)];
            }
            DISC.iter()
                .map(|&(x, y, w)| {
                    let r = x.hypot(y);
                    let (c, s) = if r == 0.0 { (1.0, 0.0) } else { (x / r, y / r) };
                    let (sa, ca) = (r * half.to_radians()).sin_cos();
                    (sa, ca, c, s, w)
                })
                .collect()
        };
        Cones {
            source: cone(divergence_deg),
            detector: cone(aperture_deg),
        }
    }

    /// Number of pairs [`Cones::pairs`] gives.
    pub fn len(&self) -> usize {
        self.source.len() * self.detector.len()
    }

    /// True if there are no pairs (never: a cone has at least its axis).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Source–detector pairs of the quadrature around the nominal pair (`l`, `v`),
    /// with weights summing to 1: the mean of f_r over them is what the instrument measures.
    pub fn pairs(&self, l: Vec3, v: Vec3) -> impl Iterator<Item = (Vec3, Vec3, f64)> + '_ {
        // The detector's directions once, not once per source direction.
        let mut detector = [(Vec3::new(0.0, 0.0, 0.0), 0.0); DISC.len()];
        let mut count = 0;
        for (slot, d) in detector.iter_mut().zip(Cones::around(&self.detector, v)) {
            *slot = d;
            count += 1;
        }
        Cones::around(&self.source, l).flat_map(move |(li, wi)| {
            (0..count).map(move |j| {
                let (vj, wj) = detector[j];
                (li, vj, wi * wj)
            })
        })
    }

    /// `f` of each pair [`Cones::pairs`] gives, in its order, with plain loops over
    /// the two cones' directions: the fast path of a batch.
    #[inline]
    pub fn each_pair(&self, l: Vec3, v: Vec3, mut f: impl FnMut(Vec3, Vec3, f64)) {
        let mut source = [(Vec3::new(0.0, 0.0, 0.0), 0.0); DISC.len()];
        let mut detector = source;
        let (mut ns, mut nd) = (0, 0);
        for (slot, d) in source.iter_mut().zip(Cones::around(&self.source, l)) {
            *slot = d;
            ns += 1;
        }
        for (slot, d) in detector.iter_mut().zip(Cones::around(&self.detector, v)) {
            *slot = d;
            nd += 1;
        }
        for &(li, wi) in &source[..ns] {
            for &(vj, wj) in &detector[..nd] {
                f(li, vj, wi * wj);
            }
        }
    }

    /// The directions around `d`, with their weights.
    fn around(offsets: &[Offset], d: Vec3) -> impl Iterator<Item = (Vec3, f64)> + '_ {
        // Two unit vectors across d: along the azimuth and along the polar angle.
        let across = Vec3::new(-d.y, d.x, 0.0);
        let e1 = if across.norm() < 1e-12 {
            Vec3::new(0.0, 1.0, 0.0)
        } else {
            across.scale(1.0 / across.norm())
        };
        let e2 = d.cross(e1);
        offsets
            .iter()
            .map(move |&(sa, ca, c, s, w)| (d.scale(ca).plus(e1.scale(sa * c)).plus(e2.scale(sa * s)), w))
    }
}
