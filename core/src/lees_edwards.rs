//! The periodic box: Lees-Edwards for simple shear (v_host = gdot y x), a deforming rectangle
//! for pure shear.
//!
//! The box is L_x x L_y, centred on the origin: x in [-L_x/2, L_x/2), y in [-L_y/2, L_y/2). The
//! image of the box above is displaced along x by `offset * L_y`, where `offset` is the
//! accumulated shear strain kept in [-1/2, 1/2) (MODEL.md section 3). Without simple shear the
//! offset stays 0 and this is the ordinary periodic box (of the current shape, in pure shear).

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
        if dy > self.half_ly {
            dy -= self.ly;
            dx -= self.shift;
        } else if dy < -self.half_ly {
            dy += self.ly;
            dx += self.shift;
        }
        if dx > self.half_lx {
            dx -= self.lx;
        } else if dx < -self.half_lx {
            dx += self.lx;
        }
        (dx, dy)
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
}
