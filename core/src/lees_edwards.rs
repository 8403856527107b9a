//! The periodic box: Lees-Edwards for simple shear (v_host = gdot y x), a deforming rectangle
//! for pure shear.
//!
//! The box is L_x x L_y, centred on the origin: x in [-L_x/2, L_x/2), y in [-L_y/2, L_y/2). The
//! image of the box above is displaced along x by `offset * L_y`, where `offset` is the
//! accumulated shear strain kept in [-1/2, 1/2) (MODEL.md section 3). Without simple shear the
//! offset stays 0 and this is the ordinary periodic box (of the current shape, in pure shear).

use crate::lanes::Lanes;

/// The box at one instant (one integrator stage), with everything the pair loop needs precomputed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeesEdwards {
    pub lx: f64,
    pub ly: f64,
    pub half_lx: f64,
    pub half_ly: f64,
    /// Image displacement along x of the box above: offset * L_y.
    pub shift: f64,
    pub offset: f64,
}

impl LeesEdwards {
    /// A square L x L box.
    pub fn new(l: f64, offset: f64) -> Self {
        Self::rect(l, l, offset)
    }

    /// An L_x x L_y box.
    pub fn rect(lx: f64, ly: f64, offset: f64) -> Self {
        LeesEdwards {
            lx,
            ly,
            half_lx: 0.5 * lx,
            half_ly: 0.5 * ly,
            shift: offset * ly,
            offset,
        }
    }

    /// The shorter side.
    pub fn min_side(&self) -> f64 {
        if self.lx < self.ly {
            self.lx
        } else {
            self.ly
        }
    }

    /// Minimum-image separation of two points, (xj - xi, yj - yi).
    ///
    /// Valid for points within a small fraction of L outside the box (integrator stages move
    /// particles before they are wrapped at the end of a step): the interaction range is at most
    /// L/2 minus that margin, which [`crate::neighbours`] checks.
    #[inline(always)]
    pub fn separation(&self, xi: f64, yi: f64, xj: f64, yj: f64) -> (f64, f64) {
        let mut dx = xj - xi;
        let mut dy = yj - yi;
        // One test per side on the common path, |d| within half the side; the sign only for the
        // few pairs across the boundary. The same images as d > L/2 and d < -L/2 tested apart.
        if dy.abs() > self.half_ly {
            if dy > 0.0 {
                dy -= self.ly;
                dx -= self.shift;
            } else {
                dy += self.ly;
                dx += self.shift;
            }
        }
        if dx.abs() > self.half_lx {
            if dx > 0.0 {
                dx -= self.lx;
            } else {
                dx += self.lx;
            }
        }
        (dx, dy)
    }

    /// [`LeesEdwards::separation`] of [`Lanes::N`] pairs, one per lane, without branches: the
    /// image corrections are chosen by lane masks as in [`LeesEdwards::wrap_lanes`] (d - (-L) is
    /// d + L, d - 0 is d), so each lane has the bits of the scalar form.
    #[inline(always)]
    pub fn separation_lanes<L: Lanes>(&self, xi: L, yi: L, xj: L, yj: L) -> (L, L) {
        let (dx, dy) = (xj - xi, yj - yi);
        let (up, down) = (
            dy.gt(L::splat(self.half_ly)),
            dy.lt(L::splat(-self.half_ly)),
        );
        let (dx, dy) = (
            dx - image::<L>(up, down, self.shift),
            dy - image::<L>(up, down, self.ly),
        );
        let (right, left) = (
            dx.gt(L::splat(self.half_lx)),
            dx.lt(L::splat(-self.half_lx)),
        );
        (dx - image::<L>(right, left, self.lx), dy)
    }

    /// Maps a point back into the box. Crossing the top moves it to the bottom and back by the
    /// image offset, so the host velocity it sees changes by -gdot L: that is the Lees-Edwards image.
    #[inline(always)]
    pub fn wrap(&self, x: f64, y: f64) -> (f64, f64) {
        let (mut x, mut y) = (x, y);
        if y >= self.half_ly {
            y -= self.ly;
            x -= self.shift;
        } else if y < -self.half_ly {
            y += self.ly;
            x += self.shift;
        }
        if x >= self.half_lx {
            x -= self.lx;
        } else if x < -self.half_lx {
            x += self.lx;
        }
        (x, y)
    }

    /// [`LeesEdwards::wrap`] of [`Lanes::N`] points, one per lane, without branches: the image
    /// corrections are chosen by lane masks (zero where none applies; x - (-L) is x + L), so
    /// each lane has the bits of the scalar form.
    #[inline(always)]
    pub fn wrap_lanes<L: Lanes>(&self, x: L, y: L) -> (L, L) {
        let (up, down) = (y.ge(L::splat(self.half_ly)), y.lt(L::splat(-self.half_ly)));
        let (x, y) = (
            x - image::<L>(up, down, self.shift),
            y - image::<L>(up, down, self.ly),
        );
        let (right, left) = (x.ge(L::splat(self.half_lx)), x.lt(L::splat(-self.half_lx)));
        (x - image::<L>(right, left, self.lx), y)
    }
}

/// The image correction of the lanes' coordinates, one lane each: `length` where `above`,
/// -`length` where `below`, zero elsewhere (subtracted: x - (-L) is x + L, x - 0 is x, so each
/// lane has the scalar form's bits).
#[inline(always)]
pub(crate) fn image<L: Lanes>(above: L::Mask, below: L::Mask, length: f64) -> L {
    L::select(
        below,
        L::splat(-length),
        L::select(above, L::splat(length), L::splat(0.0)),
    )
}

/// Advances the image offset by a strain increment and wraps it into [-1/2, 1/2) by subtracting 1.
#[inline]
pub fn advance_offset(offset: f64, dstrain: f64) -> f64 {
    let mut o = offset + dstrain;
    if o >= 0.5 {
        o -= 1.0;
    } else if o < -0.5 {
        o += 1.0;
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separation_across_the_sheared_boundary_is_the_image_distance() {
        let b = LeesEdwards::new(10.0, 0.3);
        // j near the bottom is the image of a point at (xj + 3, yj + 10) above the top.
        let (dx, dy) = b.separation(1.0, 4.8, -1.5, -4.9);
        assert!((dy - 0.3).abs() < 1e-12);
        assert!((dx - (-1.5 + 3.0 - 1.0)).abs() < 1e-12);
    }

    #[test]
    fn wrap_keeps_points_in_the_box_and_offset_wraps_at_half() {
        let b = LeesEdwards::new(10.0, -0.45);
        let (x, y) = b.wrap(4.9, 5.1);
        assert!((-5.0..5.0).contains(&x) && (-5.0..5.0).contains(&y));
        assert!((y - (-4.9)).abs() < 1e-12);
        assert!((x - (4.9 + 4.5 - 10.0)).abs() < 1e-12);
        assert_eq!(advance_offset(0.49, 0.02), (0.49 + 0.02) - 1.0);
        assert_eq!(advance_offset(-0.5, 0.0), -0.5);
    }

    /// Points inside, on and just past every edge, beyond a corner, signed zeros, NaN; each in
    /// every lane beside others, for a sheared, a negative-offset and a rectangular box.
    fn wrap_in_lanes_of<L: Lanes>() {
        for bx in [
            LeesEdwards::new(10.0, 0.3),
            LeesEdwards::new(7.5, -0.5),
            LeesEdwards::rect(12.0, 3.0, 0.0),
        ] {
            let (hx, hy) = (bx.half_lx, bx.half_ly);
            let xs = [
                0.0,
                -0.0,
                1.25,
                hx,
                -hx,
                hx + 0.1,
                -hx - 1e-9,
                2.0 * hx,
                f64::NAN,
            ];
            let ys = [0.0, -0.0, -2.5, hy, -hy, hy + 1e-12, -hy - 0.4, f64::NAN];
            let count = xs.len() * ys.len();
            let point = |k: usize| (xs[k % count % xs.len()], ys[k % count / xs.len()]);
            for (a, b) in (0..count).flat_map(|a| (0..count).map(move |b| (a, b))) {
                // Lane m holds point a + m b: every point in every lane, beside many others.
                let at = |m: usize| point(a + m * b);
                let (x, y) = bx.wrap_lanes(L::gather(|m| at(m).0), L::gather(|m| at(m).1));
                for m in 0..L::N {
                    let (sx, sy) = bx.wrap(at(m).0, at(m).1);
                    assert_eq!(
                        (x.lane(m).to_bits(), y.lane(m).to_bits()),
                        (sx.to_bits(), sy.to_bits())
                    );
                }
            }
        }
    }

    /// Separations inside, on and just past half of every side, beyond, signed zeros and NaN,
    /// from points off both sides; each in every lane beside others.
    fn separation_in_lanes_of<L: Lanes>() {
        for bx in [
            LeesEdwards::new(10.0, 0.3),
            LeesEdwards::new(7.5, -0.5),
            LeesEdwards::rect(12.0, 3.0, 0.0),
        ] {
            let (hx, hy) = (bx.half_lx, bx.half_ly);
            let ds = [
                0.0,
                -0.0,
                0.3,
                -1.7,
                hx,
                -hx,
                hy,
                -hy,
                hx + 1e-9,
                -hy - 0.2,
                1.2 * hx,
                1.5 * hy,
                -1.5 * hx,
                f64::NAN,
            ];
            let count = ds.len() * ds.len();
            let sep = |k: usize| (ds[k % count % ds.len()], ds[k % count / ds.len()]);
            for (a, b) in (0..count).flat_map(|a| (0..count).map(move |b| (a, b))) {
                let at = |m: usize| sep(a + m * b);
                // Lane m: from (xi, yi) = (0.25 m - 1, 0.5) to that point plus the separation.
                let from = |m: usize| (0.25 * m as f64 - 1.0, 0.5);
                let to = |m: usize| (from(m).0 + at(m).0, from(m).1 + at(m).1);
                let (dx, dy) = bx.separation_lanes(
                    L::gather(|m| from(m).0),
                    L::gather(|m| from(m).1),
                    L::gather(|m| to(m).0),
                    L::gather(|m| to(m).1),
                );
                for m in 0..L::N {
                    let (sx, sy) = bx.separation(from(m).0, from(m).1, to(m).0, to(m).1);
                    assert_eq!(
                        (dx.lane(m).to_bits(), dy.lane(m).to_bits()),
                        (sx.to_bits(), sy.to_bits())
                    );
                }
            }
        }
    }

    #[test]
    fn separation_in_lanes_has_the_scalar_bits() {
        crate::lanes::in_each_lane_type!(separation_in_lanes_of);
    }

    #[test]
    fn wrap_in_lanes_has_the_scalar_bits() {
        crate::lanes::in_each_lane_type!(wrap_in_lanes_of);
    }
}
