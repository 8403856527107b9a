//! Shortest distance between two spine segments (MODEL.md section 2, "Contact").
//!
//! Spine i is the segment s u_i, s in [-h_i, h_i], around the origin; spine j is dr + t u_j,
//! t in [-h_j, h_j]. Both directions are unit vectors. The closest points minimise the convex
//! quadratic |s u_i - dr - t u_j|^2 over the rectangle of (s, t); for non-parallel spines the
//! clamp-then-reproject sequence (Ericson, Real-Time Collision Detection, 5.1.9) finds the exact
//! minimiser. Parallel and anti-parallel spines have a line of minimisers: we take the midpoint of
//! the overlapping projection interval, as MODEL.md asks, so the choice is symmetric and the torque
//! of exactly parallel rods vanishes. Zero-length spines (h = 0), crossing spines (distance 0) and
//! coincident centres need no special branch: every path stays finite.

use glam::DVec2;

use crate::lanes::Lanes;

/// Below this 1 - (u_i . u_j)^2 the spines are treated as parallel: the angle between them is
/// below about 1e-7, where the general formula loses every digit to cancellation.
pub const PARALLEL_EPS: f64 = 1e-14;

/// Closest-point parameters on the two spines.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestPoints {
    /// Position of the closest point on spine i along u_i, from centre i.
    pub s: f64,
    /// Position of the closest point on spine j along u_j, from centre j.
    pub t: f64,
}

#[inline(always)]
fn clamp(v: f64, h: f64) -> f64 {
    if v > h {
        h
    } else if v < -h {
        -h
    } else {
        v
    }
}

/// `clamp(num / den, h)` for `den` > 0 and `h` >= 0, with the same bits, without the division
/// where `num` is beyond the rounded product h den. A float above that product is above the
/// exact h den (the product is rounded to the nearest float, and the next float up is beyond
/// it), so the exact quotient is above h, its rounding is at least h (rounding is monotonic and
/// h is a float), and the clamp returns h: what this returns. The same below -h den. Short
/// spines clamp nearly always (at alpha = 0.001 the free closest point is of the order of D,
/// h = D/2000), and the division sat on the path of every pair's closest points.
#[inline(always)]
fn clamp_quotient(num: f64, den: f64, h: f64) -> f64 {
    let bound = h * den;
    if num > bound {
        h
    } else if num < -bound {
        -h
    } else {
        clamp(num / den, h)
    }
}

/// Closest points between spine i (centre 0, direction `ui`, half-length `hi`) and spine j
/// (centre `dr`, direction `uj`, half-length `hj`).
#[inline(always)]
pub fn spine_closest_points(dr: DVec2, ui: DVec2, hi: f64, uj: DVec2, hj: f64) -> ClosestPoints {
    let b = ui.dot(uj);
    // Minimising over s for fixed t gives s = p + b t; over t for fixed s gives t = b s - q.
    let p = ui.dot(dr);
    let q = uj.dot(dr);
    let den = 1.0 - b * b;
    let mut s;
    if den > PARALLEL_EPS {
        s = clamp_quotient(p - b * q, den, hi);
    } else {
        // Parallel: j's spine projects onto i's line as the interval p +- hj.
        let lo = if p - hj > -hi { p - hj } else { -hi };
        let up = if p + hj < hi { p + hj } else { hi };
        s = if lo <= up {
            0.5 * (lo + up)
        } else if p > 0.0 {
            hi
        } else {
            -hi
        };
    }
    let t_free = b * s - q;
    let t = clamp(t_free, hj);
    if t != t_free {
        s = clamp(p + b * t, hi);
    }
    ClosestPoints { s, t }
}

/// [`clamp`] in lanes.
#[inline(always)]
fn clamp_lanes<L: Lanes>(v: L, h: L) -> L {
    // select(v > h, h, v), then select(v < -h, -h, v): on x86 one minpd and one maxpd
    // instead of eight instructions (F2::lesser, F2::greater).
    L::greater(-h, L::lesser(h, v))
}

/// [`spine_closest_points`] of [`Lanes::N`] pairs, one per lane: (s, t) with the same bits.
/// Both the general and the parallel case are computed and the lane's case chosen.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn spine_closest_points_in_lanes<L: Lanes>(
    dx: L,
    dy: L,
    uix: L,
    uiy: L,
    hi: L,
    ujx: L,
    ujy: L,
    hj: L,
) -> (L, L) {
    let b = uix * ujx + uiy * ujy;
    let p = uix * dx + uiy * dy;
    let q = ujx * dx + ujy * dy;
    let den = L::splat(1.0) - b * b;
    let general = clamp_lanes((p - b * q) / den, hi);
    let (lo, up) = (p - hj, p + hj);
    let (lo, up) = (L::greater(lo, -hi), L::lesser(up, hi));
    let end = L::select(p.gt(L::splat(0.0)), hi, -hi);
    let parallel = L::select(lo.le(up), L::splat(0.5) * (lo + up), end);
    let s = L::select(den.gt(L::splat(PARALLEL_EPS)), general, parallel);
    let t_free = b * s - q;
    let t = clamp_lanes(t_free, hj);
    let s = L::select(t.ne(t_free), clamp_lanes(p + b * t, hi), s);
    (s, t)
}

/// The vector from the closest point on spine j to the closest point on spine i: p_i - p_j.
#[inline(always)]
pub fn closest_separation(dr: DVec2, ui: DVec2, uj: DVec2, c: ClosestPoints) -> DVec2 {
    ui * c.s - dr - uj * c.t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dist(dr: DVec2, ui: DVec2, hi: f64, uj: DVec2, hj: f64) -> f64 {
        let c = spine_closest_points(dr, ui, hi, uj, hj);
        let w = closest_separation(dr, ui, uj, c);
        crate::lanes::sqrt(w.dot(w))
    }

    /// Brute force: minimum over a fine grid on both segments plus exact point-segment distances
    /// from the four endpoints (the minimum of two segments is at an endpoint or an interior crossing).
    fn brute(dr: DVec2, ui: DVec2, hi: f64, uj: DVec2, hj: f64) -> f64 {
        let point_seg = |p: DVec2, c: DVec2, u: DVec2, h: f64| {
            let t = clamp((p - c).dot(u), h);
            let w = p - (c + u * t);
            crate::lanes::sqrt(w.dot(w))
        };
        let mut m = f64::INFINITY;
        for &s in &[-hi, hi] {
            m = m.min(point_seg(ui * s, dr, uj, hj));
        }
        for &t in &[-hj, hj] {
            m = m.min(point_seg(dr + uj * t, DVec2::ZERO, ui, hi));
        }
        // Proper crossing: the segments intersect.
        let cross = |a: DVec2, b: DVec2| a.x * b.y - a.y * b.x;
        let den = cross(ui, uj);
        if den.abs() > 1e-12 {
            let s = cross(dr, uj) / den;
            let t = cross(dr, ui) / den;
            if s.abs() <= hi && t.abs() <= hj {
                m = 0.0;
            }
        }
        m
    }

    fn unit(th: f64) -> DVec2 {
        DVec2::new(libm::cos(th), libm::sin(th))
    }

    /// The shortcut of [`clamp_quotient`] gives the bits of the clamped division for every
    /// input: near the bound (num within a few ulps of h den, where the shortcut and the
    /// division part), for h = 0 and subnormal h, tiny and unit den, and random numbers.
    #[test]
    fn the_clamped_quotient_has_the_bits_of_the_division() {
        let up = |x: f64, k: i64| f64::from_bits((x.to_bits() as i64 + k) as u64);
        let mut uniform = crate::testing::uniform(11);
        let hs = [0.0, 5e-324, 1e-310, 0.0005, 0.0007, 0.5, 0.7, 1.5, 3.0];
        let dens = [PARALLEL_EPS * 1.5, 1e-9, 0.01, 0.3, 0.999, 1.0];
        for &h in &hs {
            for &den in &dens {
                let edge = h * den;
                let mut nums = [0.0; 64];
                for (k, v) in nums.iter_mut().enumerate().take(24) {
                    let x = if edge > 0.0 {
                        up(edge, k as i64 - 12)
                    } else {
                        up(0.0, k as i64)
                    };
                    *v = if k % 2 == 0 { x } else { -x };
                }
                for v in nums.iter_mut().skip(24) {
                    *v = (uniform() - 0.5) * 4.0 * (h + 1e-300) * den;
                }
                for &num in &nums {
                    let (got, want) = (clamp_quotient(num, den, h), clamp(num / den, h));
                    assert_eq!(
                        got.to_bits(),
                        want.to_bits(),
                        "num {num:e}, den {den:e}, h {h:e}"
                    );
                }
            }
        }
        for _ in 0..100_000 {
            let (h, den) = (uniform() * 2.0, PARALLEL_EPS + uniform());
            let num = (uniform() - 0.5) * 6.0;
            let (got, want) = (clamp_quotient(num, den, h), clamp(num / den, h));
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "num {num:e}, den {den:e}, h {h:e}"
            );
        }
        let nan = clamp_quotient(f64::NAN, 0.5, 0.5);
        assert!(nan.is_nan() && clamp(f64::NAN / 0.5, 0.5).is_nan());
    }

    #[test]
    fn agrees_with_brute_force_on_a_sweep_of_geometries() {
        let mut k = 0u32;
        for ix in -6..=6 {
            for iy in -6..=6 {
                for it in 0..12 {
                    for jt in 0..12 {
                        let dr = DVec2::new(ix as f64 * 0.37, iy as f64 * 0.29);
                        let (ui, uj) = (unit(it as f64 * 0.41), unit(jt as f64 * 0.53 + 0.1));
                        let (hi, hj) = (0.5 + 0.1 * (k % 3) as f64, 0.7 * (k % 2) as f64);
                        k += 1;
                        let (a, b) = (dist(dr, ui, hi, uj, hj), brute(dr, ui, hi, uj, hj));
                        assert!(
                            (a - b).abs() < 1e-12,
                            "dr {dr:?} ui {ui:?} uj {uj:?}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn parallel_side_by_side_takes_the_middle_of_the_overlap() {
        let u = DVec2::X;
        // j shifted by 0.4 along the spine and 0.8 across: overlap interval [-0.1, 0.5] on i.
        let c = spine_closest_points(DVec2::new(0.4, 0.8), u, 0.5, u, 0.5);
        assert!((c.s - 0.2).abs() < 1e-15 && (c.t - (-0.2)).abs() < 1e-15);
        // Anti-parallel gives the same points.
        let c2 = spine_closest_points(DVec2::new(0.4, 0.8), u, 0.5, -u, 0.5);
        assert!((c2.s - 0.2).abs() < 1e-15 && (c2.t - 0.2).abs() < 1e-15);
        assert!((dist(DVec2::new(0.4, 0.8), u, 0.5, u, 0.5) - 0.8).abs() < 1e-15);
        // Collinear with a gap: nearest endpoints.
        assert!((dist(DVec2::new(1.5, 0.0), u, 0.5, u, 0.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn degenerate_cases_stay_finite() {
        let u = unit(0.3);
        // Coincident centres, crossing spines, zero-length spines, identical spines.
        for &(dr, ui, hi, uj, hj) in &[
            (DVec2::ZERO, u, 0.5, unit(1.2), 0.5),
            (DVec2::ZERO, u, 0.5, u, 0.5),
            (DVec2::ZERO, u, 0.0, u, 0.0),
            (DVec2::new(0.3, 0.1), u, 0.0, unit(2.0), 0.0),
            (DVec2::new(0.01, -0.02), u, 1.0, unit(2.0), 1.0),
        ] {
            let c = spine_closest_points(dr, ui, hi, uj, hj);
            assert!(c.s.is_finite() && c.t.is_finite());
            assert!(c.s.abs() <= hi && c.t.abs() <= hj);
            let d = dist(dr, ui, hi, uj, hj);
            assert!((d - brute(dr, ui, hi, uj, hj)).abs() < 1e-12);
        }
        // Crossed spines: zero up to rounding of the closest points.
        assert!(dist(DVec2::new(0.01, -0.02), u, 1.0, unit(2.0), 1.0) < 1e-15);
    }
}
