//! Two f64 lanes: packed square roots, divisions and products for the loops over particles
//! (the orientation update: a square root and four divisions per particle) and over listed
//! pairs (two pairs per evaluation, comparisons as lane masks and selects instead of branches).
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
        #[inline(always)]
        pub fn gt(self, o: F2) -> M2 {
            M2(unsafe { _mm_cmpgt_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn lt(self, o: F2) -> M2 {
            M2(unsafe { _mm_cmplt_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn le(self, o: F2) -> M2 {
            M2(unsafe { _mm_cmple_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn ge(self, o: F2) -> M2 {
            M2(unsafe { _mm_cmpge_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn ne(self, o: F2) -> M2 {
            M2(unsafe { _mm_cmpneq_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn abs(self) -> F2 {
            F2(unsafe { _mm_andnot_pd(_mm_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        pub fn negated(self) -> F2 {
            F2(unsafe { _mm_xor_pd(_mm_set1_pd(-0.0), self.0) })
        }
        /// `a` in the lanes where `m` holds, `b` in the others.
        #[inline(always)]
        pub fn select(m: M2, a: F2, b: F2) -> F2 {
            F2(unsafe { _mm_or_pd(_mm_and_pd(m.0, a.0), _mm_andnot_pd(m.0, b.0)) })
        }
        /// `a` in the lanes where a < b, `b` in the others (NaN and equal lanes too): one
        /// `minpd`, whose definition this is, for `select(a.lt(b), a, b)`'s four instructions.
        #[inline(always)]
        pub fn lesser(a: F2, b: F2) -> F2 {
            F2(unsafe { _mm_min_pd(a.0, b.0) })
        }
        /// `a` in the lanes where a > b, `b` in the others (NaN and equal lanes too): one
        /// `maxpd`, whose definition this is.
        #[inline(always)]
        pub fn greater(a: F2, b: F2) -> F2 {
            F2(unsafe { _mm_max_pd(a.0, b.0) })
        }
    }

    /// The square root of one f64 through the SSE2 intrinsic rather than libm's inline
    /// assembly: in the step's AVX2 copy the compiler encodes it as `vsqrtsd`, while the
    /// assembly stays a legacy-encoded `sqrtsd`, which after 256-bit instructions made the
    /// observed disk steps 1.3 times slower than the build without the AVX2 copy (111 against
    /// 86 ns per particle-step, N = 16384, the first 2000 steps from the start).
    #[inline(always)]
    pub fn sqrt(x: f64) -> f64 {
        unsafe { _mm_cvtsd_f64(_mm_sqrt_pd(_mm_set_sd(x))) }
    }

    /// A lane mask (all bits set where the comparison holds).
    #[derive(Clone, Copy)]
    pub struct M2(__m128d);

    impl M2 {
        #[inline(always)]
        pub fn and(self, o: M2) -> M2 {
            M2(unsafe { _mm_and_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn complement(self) -> M2 {
            M2(unsafe { _mm_xor_pd(self.0, _mm_castsi128_pd(_mm_set1_epi32(-1))) })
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
        #[inline(always)]
        pub fn gt(self, o: F2) -> M2 {
            M2(unsafe { vcgtq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn lt(self, o: F2) -> M2 {
            M2(unsafe { vcltq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn le(self, o: F2) -> M2 {
            M2(unsafe { vcleq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn ge(self, o: F2) -> M2 {
            M2(unsafe { vcgeq_f64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn ne(self, o: F2) -> M2 {
            M2(unsafe { vceqq_f64(self.0, o.0) }).complement()
        }
        #[inline(always)]
        pub fn abs(self) -> F2 {
            F2(unsafe { vabsq_f64(self.0) })
        }
        #[inline(always)]
        pub fn negated(self) -> F2 {
            F2(unsafe { vnegq_f64(self.0) })
        }
        /// `a` in the lanes where `m` holds, `b` in the others.
        #[inline(always)]
        pub fn select(m: M2, a: F2, b: F2) -> F2 {
            F2(unsafe { vbslq_f64(m.0, a.0, b.0) })
        }
    }

    /// The square root of one f64 (libm's, the hardware instruction).
    #[inline(always)]
    pub fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }

    /// A lane mask (all bits set where the comparison holds).
    #[derive(Clone, Copy)]
    pub struct M2(uint64x2_t);

    impl M2 {
        #[inline(always)]
        pub fn and(self, o: M2) -> M2 {
            M2(unsafe { vandq_u64(self.0, o.0) })
        }
        #[inline(always)]
        pub fn complement(self) -> M2 {
            M2(unsafe { vreinterpretq_u64_u32(vmvnq_u32(vreinterpretq_u32_u64(self.0))) })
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
        #[inline(always)]
        pub fn gt(self, o: F2) -> M2 {
            M2(self.0 > o.0, self.1 > o.1)
        }
        #[inline(always)]
        pub fn lt(self, o: F2) -> M2 {
            M2(self.0 < o.0, self.1 < o.1)
        }
        #[inline(always)]
        pub fn le(self, o: F2) -> M2 {
            M2(self.0 <= o.0, self.1 <= o.1)
        }
        #[inline(always)]
        pub fn ge(self, o: F2) -> M2 {
            M2(self.0 >= o.0, self.1 >= o.1)
        }
        #[inline(always)]
        pub fn ne(self, o: F2) -> M2 {
            M2(self.0 != o.0, self.1 != o.1)
        }
        #[inline(always)]
        pub fn abs(self) -> F2 {
            F2(libm::fabs(self.0), libm::fabs(self.1))
        }
        #[inline(always)]
        pub fn negated(self) -> F2 {
            F2(-self.0, -self.1)
        }
        /// `a` in the lanes where `m` holds, `b` in the others.
        #[inline(always)]
        pub fn select(m: M2, a: F2, b: F2) -> F2 {
            F2(if m.0 { a.0 } else { b.0 }, if m.1 { a.1 } else { b.1 })
        }
    }

    /// The square root of one f64 (libm's).
    #[inline(always)]
    pub fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }

    /// A lane mask.
    #[derive(Clone, Copy)]
    pub struct M2(bool, bool);

    impl M2 {
        #[inline(always)]
        pub fn and(self, o: M2) -> M2 {
            M2(self.0 && o.0, self.1 && o.1)
        }
        #[inline(always)]
        pub fn complement(self) -> M2 {
            M2(!self.0, !self.1)
        }
    }
}

/// The correctly rounded square root of one f64 (the scalar code's: use it, not `libm::sqrt`,
/// in anything the step's AVX2 copy runs).
pub use imp::sqrt;
pub use imp::{F2, M2};

/// [`F2::lesser`] and [`F2::greater`] where no instruction is defined as they are (NEON's
/// `fmin` / `fmax` return NaN for a NaN lane and order -0 below +0; x86's `minpd` / `maxpd`
/// are these selects).
#[cfg(not(all(
    any(target_arch = "x86_64", target_arch = "x86"),
    target_feature = "sse2",
    not(feature = "soft-float")
)))]
impl F2 {
    /// `a` in the lanes where a < b, `b` in the others (NaN and equal lanes too).
    #[inline(always)]
    pub fn lesser(a: F2, b: F2) -> F2 {
        F2::select(a.lt(b), a, b)
    }
    /// `a` in the lanes where a > b, `b` in the others (NaN and equal lanes too).
    #[inline(always)]
    pub fn greater(a: F2, b: F2) -> F2 {
        F2::select(a.gt(b), a, b)
    }
}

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

impl core::ops::Neg for F2 {
    type Output = F2;
    #[inline(always)]
    fn neg(self) -> F2 {
        F2::negated(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scalar_square_root_is_libms() {
        // Every binade from the subnormals up, and ulps around squares; also the special values.
        let mut x = f64::from_bits(1);
        while x < f64::MAX / 4.0 {
            for v in [x, x * 1.37, x * 3.99] {
                assert_eq!(sqrt(v).to_bits(), libm::sqrt(v).to_bits(), "sqrt({v:e})");
            }
            x *= 4.0;
        }
        for k in 1..2000u64 {
            let sq = (k * k) as f64;
            for v in [
                sq,
                f64::from_bits(sq.to_bits() + 1),
                f64::from_bits(sq.to_bits() - 1),
            ] {
                assert_eq!(sqrt(v).to_bits(), libm::sqrt(v).to_bits(), "sqrt({v:e})");
            }
        }
        for v in [0.0, -0.0, f64::INFINITY, f64::MAX, f64::MIN_POSITIVE] {
            assert_eq!(sqrt(v).to_bits(), libm::sqrt(v).to_bits(), "sqrt({v:e})");
        }
        assert!(sqrt(-1.0).is_nan() && sqrt(f64::NAN).is_nan());
    }

    #[test]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // the NaN lanes are the point
    fn lanes_are_the_scalar_operations() {
        let vals = [
            2.0,
            0.7,
            1e-300,
            3.0e5,
            0.0,
            -0.0,
            -1.5,
            1.0 / 3.0,
            f64::NAN,
        ];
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
                if a >= 0.0 {
                    assert_eq!(sqrt(a).to_bits(), libm::sqrt(a).to_bits(), "sqrt({a})");
                }
                same(-x, (-a, -b));
                same(x.abs(), (libm::fabs(a), libm::fabs(b)));
                let pick = |m: M2| F2::select(m, x, y);
                let sel = |c: bool, d: bool| (if c { a } else { b }, if d { b } else { a });
                same(pick(x.gt(y)), sel(a > b, b > a));
                same(pick(x.lt(y)), sel(a < b, b < a));
                same(pick(x.le(y)), sel(a <= b, b <= a));
                same(pick(x.ge(y)), sel(a >= b, b >= a));
                same(pick(x.ne(y)), sel(a != b, b != a));
                same(pick(x.gt(y).complement()), sel(!(a > b), !(b > a)));
                same(pick(x.ge(y).and(x.le(y))), sel(a == b, b == a));
                // minpd / maxpd's definitions, NaN and signed zeros included.
                same(F2::lesser(x, y), sel(a < b, b < a));
                same(F2::greater(x, y), sel(a > b, b > a));
            }
        }
    }
}
