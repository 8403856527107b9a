//! Two f64 lanes: packed square roots, divisions and products for the loops over particles
//! (the orientation update: a square root and four divisions per particle).
//!
//! The compiler cannot vectorise a loop that calls `libm::sqrt` (it is inline assembly on x86),
//! and `f64::sqrt` is not in `core`, so those loops use these two-lane values instead. Every
//! operation is the IEEE operation of each lane (correctly rounded `+ - * / sqrt`), so a lane holds the same bits as the scalar code: DESIGN.md rule 1.
//! SSE2 (every x86-64 and our i686 target) and NEON (every aarch64) have them; other targets,
//! and the `soft-float` build that checks the software square root, use two scalars.
//!
//! This is the only module of the core with `unsafe`: the intrinsics are `unsafe` to call only
//! because they need their target feature, which the `cfg` of the module guarantees at compile time;
//! none of them touches memory.
#![allow(unsafe_code)]

#[cfg(all(
    any(target_arch = "x86_64", target_arch = "x86"),
    target_feature = "sse2",
    not(feature = "soft-float")
))]
mod imp {
    #[cfg(target_arch = "x86")]
    use core::arch::x86::*;
    #[cfg(target_arch = "x86_64")]
    use core::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub struct F2(__m128d);

    // SAFETY (every block below): SSE2 is enabled at compile time (the module's cfg), the
    // intrinsics need nothing else and access no memory.
    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> F2 {
            F2(unsafe { _mm_set_pd(b, a) })
        }
        #[inline(always)]
        pub fn splat(a: f64) -> F2 {
            F2(unsafe { _mm_set1_pd(a) })
        }
        #[inline(always)]
        pub fn lanes(self) -> (f64, f64) {
            unsafe {
                (
                    _mm_cvtsd_f64(self.0),
                    _mm_cvtsd_f64(_mm_unpackhi_pd(self.0, self.0)),
                )
            }
        }
        #[inline(always)]
        pub fn plus(self, o: F2) -> F2 {
            F2(unsafe { _mm_add_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn minus(self, o: F2) -> F2 {
            F2(unsafe { _mm_sub_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn times(self, o: F2) -> F2 {
            F2(unsafe { _mm_mul_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn over(self, o: F2) -> F2 {
            F2(unsafe { _mm_div_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sqrt(self) -> F2 {
            F2(unsafe { _mm_sqrt_pd(self.0) })
        }
    }
}

#[cfg(all(
    target_arch = "aarch64",
    target_feature = "neon",
    not(feature = "soft-float")
))]
mod imp {
    use core::arch::aarch64::*;

    #[derive(Clone, Copy)]
    pub struct F2(float64x2_t);

    // SAFETY (every block below): NEON is enabled at compile time (the module's cfg), the
    // intrinsics need nothing else and access no memory.
    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> F2 {
            F2(unsafe { vsetq_lane_f64::<1>(b, vdupq_n_f64(a)) })
        }
        #[inline(always)]
        pub fn splat(a: f64) -> F2 {
            F2(unsafe { vdupq_n_f64(a) })
        }
        #[inline(always)]
        pub fn lanes(self) -> (f64, f64) {
            unsafe { (vgetq_lane_f64::<0>(self.0), vgetq_lane_f64::<1>(self.0)) }
        }
        #[inline(always)]
        pub fn plus(self, o: F2) -> F2 {
            F2(unsafe { vaddq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn minus(self, o: F2) -> F2 {
            F2(unsafe { vsubq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn times(self, o: F2) -> F2 {
            F2(unsafe { vmulq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn over(self, o: F2) -> F2 {
            F2(unsafe { vdivq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn sqrt(self) -> F2 {
            F2(unsafe { vsqrtq_f64(self.0) })
        }
    }
}

#[cfg(not(any(
    all(
        any(target_arch = "x86_64", target_arch = "x86"),
        target_feature = "sse2",
        not(feature = "soft-float")
    ),
    all(
        target_arch = "aarch64",
        target_feature = "neon",
        not(feature = "soft-float")
    )
)))]
mod imp {
    #[derive(Clone, Copy)]
    pub struct F2(f64, f64);

    impl F2 {
        #[inline(always)]
        pub fn new(a: f64, b: f64) -> F2 {
            F2(a, b)
        }
        #[inline(always)]
        pub fn splat(a: f64) -> F2 {
            F2(a, a)
        }
        #[inline(always)]
        pub fn lanes(self) -> (f64, f64) {
            (self.0, self.1)
        }
        #[inline(always)]
        pub fn plus(self, o: F2) -> F2 {
            F2(self.0 + o.0, self.1 + o.1)
        }
        #[inline(always)]
        pub fn minus(self, o: F2) -> F2 {
            F2(self.0 - o.0, self.1 - o.1)
        }
        #[inline(always)]
        pub fn times(self, o: F2) -> F2 {
            F2(self.0 * o.0, self.1 * o.1)
        }
        #[inline(always)]
        pub fn over(self, o: F2) -> F2 {
            F2(self.0 / o.0, self.1 / o.1)
        }
        #[inline(always)]
        pub fn sqrt(self) -> F2 {
            F2(libm::sqrt(self.0), libm::sqrt(self.1))
        }
    }
}

pub use imp::F2;

macro_rules! binary {
    ($trait:ident, $method:ident, $lane:ident) => {
        impl core::ops::$trait for F2 {
            type Output = F2;
            #[inline(always)]
            fn $method(self, o: F2) -> F2 {
                self.$lane(o)
            }
        }
    };
}
binary!(Add, add, plus);
binary!(Sub, sub, minus);
binary!(Mul, mul, times);
binary!(Div, div, over);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_are_the_scalar_operations() {
        let vals = [2.0, 0.7, 1e-300, 3.0e5, 0.0, -1.5, 1.0 / 3.0];
        for &a in &vals {
            for &b in &vals {
                let (x, y) = (F2::new(a, b), F2::new(b, a));
                let same = |v: F2, s: (f64, f64)| {
                    let (p, q) = v.lanes();
                    assert_eq!(p.to_bits(), s.0.to_bits(), "{a} {b}");
                    assert_eq!(q.to_bits(), s.1.to_bits(), "{a} {b}");
                };
                same(x + y, (a + b, b + a));
                same(x - y, (a - b, b - a));
                same(x * y, (a * b, b * a));
                same(x / y, (a / b, b / a));
                if a >= 0.0 && b >= 0.0 {
                    same(x.sqrt(), (libm::sqrt(a), libm::sqrt(b)));
                }
            }
        }
    }
}
