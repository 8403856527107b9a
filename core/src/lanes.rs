//! Two f64 lanes: packed square roots, divisions and products for the loops over particles
//! (the orientation update: a square root and a division per particle with torques) and over
//! listed pairs (two pairs per evaluation, comparisons as lane masks and selects instead of
//! branches); and, in the step's AVX2 copy, four lanes (`F4`, private to the crate), or eight
//! in its AVX-512 twins (`F8`, likewise) where the processor has AVX-512F and DQ. The pair
//! kernels, the velocities and the per-particle updates are written once over [`Lanes`].
//!
//! The compiler cannot vectorise a loop that calls `libm::sqrt` (it is inline assembly on x86),
//! and `f64::sqrt` is not in `core`, so those loops use these two-lane values instead. Every
//! operation is the IEEE operation of each lane (correctly rounded `+ - * / sqrt`), so a lane holds the same bits as the scalar code: DESIGN.md rule 1.
//! SSE2 (every x86-64 and our i686 target) and NEON (every aarch64) have them; other targets,
//! and the `soft-float` build that checks the software square root, use two scalars.
//!
//! This is the only module of the core with `unsafe`: the intrinsics are `unsafe` to call only
//! because they need their target feature, which the `cfg` of the module guarantees at compile time
//! for [`F2`], and the AVX2 step for `F4` at run time (its module's text); none of them touches
//! memory.
#![allow(unsafe_code)]

/// Methods that each wrap one intrinsic of two operands: `name = intrinsic` for the arithmetic
/// (lanes to lanes) and for the comparisons (lanes to a mask). Inside an `impl` of a one-field
/// lane type whose intrinsics the enclosing `cfg` guarantees (the SAFETY notes there).
#[allow(unused_macros)]
macro_rules! wrap_intrinsics {
    ($f:ident, $m:ident; arithmetic { $($a:ident = $ai:expr),* }; compare { $($c:ident = $ci:expr),* }) => {
        $(
            #[inline(always)]
            pub fn $a(self, o: $f) -> $f {
                $f(unsafe { ($ai)(self.0, o.0) })
            }
        )*
        $(
            #[inline(always)]
            pub fn $c(self, o: $f) -> $m {
                $m(unsafe { ($ci)(self.0, o.0) })
            }
        )*
    };
}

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
        wrap_intrinsics!(F2, M2;
        arithmetic { plus = _mm_add_pd, minus = _mm_sub_pd, times = _mm_mul_pd, over = _mm_div_pd };
        compare {
            gt = _mm_cmpgt_pd, lt = _mm_cmplt_pd, le = _mm_cmple_pd, ge = _mm_cmpge_pd,
            ne = _mm_cmpneq_pd
        });
        #[inline(always)]
        pub fn sqrt(self) -> F2 {
            F2(unsafe { _mm_sqrt_pd(self.0) })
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
        #[inline(always)]
        pub fn any(self) -> bool {
            unsafe { _mm_movemask_pd(self.0) != 0 }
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
        #[inline(always)]
        pub fn any(self) -> bool {
            unsafe { vmaxvq_u32(vreinterpretq_u32_u64(self.0)) != 0 }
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
        #[inline(always)]
        pub fn any(self) -> bool {
            self.0 || self.1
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

/// A pack of f64 lanes, as the pair kernels' lane code is written: once, for [`F2`] everywhere
/// and for `F4` in the step's AVX2 copy. Every operation is each lane's IEEE operation, so a
/// lane holds the scalar code's bits whatever the width.
pub trait Lanes:
    Copy
    + core::ops::Add<Output = Self>
    + core::ops::Sub<Output = Self>
    + core::ops::Mul<Output = Self>
    + core::ops::Div<Output = Self>
    + core::ops::Neg<Output = Self>
{
    /// A lane mask of this width.
    type Mask: LaneMask;
    /// The number of lanes.
    const N: usize;
    fn splat(a: f64) -> Self;
    /// Lane k holds `f(k)`.
    fn gather(f: impl Fn(usize) -> f64) -> Self;
    /// The value of lane `k` (below [`Lanes::N`]).
    fn lane(self, k: usize) -> f64;
    fn sqrt(self) -> Self;
    fn gt(self, o: Self) -> Self::Mask;
    fn lt(self, o: Self) -> Self::Mask;
    fn le(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn ne(self, o: Self) -> Self::Mask;
    /// `a` in the lanes where `m` holds, `b` in the others.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// `a` in the lanes where a < b, `b` in the others (NaN and equal lanes too).
    fn lesser(a: Self, b: Self) -> Self;
    /// `a` in the lanes where a > b, `b` in the others (NaN and equal lanes too).
    fn greater(a: Self, b: Self) -> Self;
    /// Lane k of the first holds `s[2 k]`, of the second `s[2 k + 1]`, for the first
    /// 2 [`Lanes::N`] elements of `s` (pairs side by side, such as force pairs (F_x, F_y)).
    fn load_pairs(s: &[f64]) -> (Self, Self);
    /// Lane k holds `s[k]`, for the first [`Lanes::N`] elements of `s` (the compiler turns
    /// this into one load of consecutive elements).
    #[inline(always)]
    fn load(s: &[f64]) -> Self {
        let s = &s[..Self::N];
        Self::gather(|k| s[k])
    }
    /// Writes lane k to `s[k]`, for the first [`Lanes::N`] elements of `s`.
    #[inline(always)]
    fn store(self, s: &mut [f64]) {
        for (k, v) in s[..Self::N].iter_mut().enumerate() {
            *v = self.lane(k);
        }
    }
}

/// A lane mask of a [`Lanes`] type.
pub trait LaneMask: Copy {
    fn and(self, o: Self) -> Self;
    fn complement(self) -> Self;
    /// Whether the mask holds in some lane.
    fn any(self) -> bool;
}

/// [`Lanes`] and [`LaneMask`] from the inherent methods of the same names.
macro_rules! lanes_from_inherent {
    (@compare $f:ident, $m:ident; $($c:ident),*) => {
        $(
            #[inline(always)]
            fn $c(self, o: $f) -> $m {
                $f::$c(self, o)
            }
        )*
    };
    (@pick $f:ident; $($p:ident),*) => {
        $(
            #[inline(always)]
            fn $p(a: $f, b: $f) -> $f {
                $f::$p(a, b)
            }
        )*
    };
    ($f:ident, $m:ident, $n:expr) => {
        impl Lanes for $f {
            type Mask = $m;
            const N: usize = $n;
            #[inline(always)]
            fn splat(a: f64) -> $f {
                $f::splat(a)
            }
            #[inline(always)]
            fn gather(f: impl Fn(usize) -> f64) -> $f {
                $f::gather(f)
            }
            #[inline(always)]
            fn lane(self, k: usize) -> f64 {
                $f::lane(self, k)
            }
            #[inline(always)]
            fn load_pairs(s: &[f64]) -> ($f, $f) {
                $f::load_pairs(s)
            }
            #[inline(always)]
            fn sqrt(self) -> $f {
                $f::sqrt(self)
            }
            lanes_from_inherent!(@compare $f, $m; gt, lt, le, ge, ne);
            #[inline(always)]
            fn select(m: $m, a: $f, b: $f) -> $f {
                $f::select(m, a, b)
            }
            lanes_from_inherent!(@pick $f; lesser, greater);
        }
        impl LaneMask for $m {
            #[inline(always)]
            fn and(self, o: $m) -> $m {
                $m::and(self, o)
            }
            #[inline(always)]
            fn complement(self) -> $m {
                $m::complement(self)
            }
            #[inline(always)]
            fn any(self) -> bool {
                $m::any(self)
            }
        }
    };
}

impl F2 {
    /// Lane k holds `f(k)`.
    #[inline(always)]
    pub fn gather(f: impl Fn(usize) -> f64) -> F2 {
        F2::new(f(0), f(1))
    }
    /// [`Lanes::load_pairs`].
    #[inline(always)]
    pub fn load_pairs(s: &[f64]) -> (F2, F2) {
        let s = &s[..4];
        (F2::new(s[0], s[2]), F2::new(s[1], s[3]))
    }
    /// The value of lane `k` (0 or 1).
    #[inline(always)]
    pub fn lane(self, k: usize) -> f64 {
        let (a, b) = self.lanes();
        if k == 0 {
            a
        } else {
            b
        }
    }
}

lanes_from_inherent!(F2, M2, 2);

/// Four f64 lanes in one 256-bit AVX register, for the pair loop of the step's AVX2 copy: the
/// same operations as [`F2`], twice as many pairs per instruction (the division and square root
/// of a 256-bit register take about as long as those of a 128-bit one on the AMD processors).
///
/// Only this crate makes them (the module is private), and only in code that runs below
/// `Sim::advance_avx2`, on a processor the caller checked for AVX2 (`Sim::use_avx2` is
/// `unsafe`): that is the safety argument of every intrinsic here. Made anywhere else, on a
/// processor without AVX, they would be undefined behaviour.
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
mod wide {
    use core::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub struct F4(__m256d);

    /// A lane mask (all bits set where the comparison holds).
    #[derive(Clone, Copy)]
    pub struct M4(__m256d);

    // SAFETY (every block below): F4 and M4 exist only in the step's AVX2 copy (the module
    // doc), the intrinsics need AVX and access no memory.
    impl F4 {
        #[inline(always)]
        pub fn splat(a: f64) -> F4 {
            F4(unsafe { _mm256_set1_pd(a) })
        }
        #[inline(always)]
        pub fn gather(f: impl Fn(usize) -> f64) -> F4 {
            let (a, b, c, d) = (f(0), f(1), f(2), f(3));
            F4(unsafe { _mm256_set_pd(d, c, b, a) })
        }
        #[inline(always)]
        pub fn lane(self, k: usize) -> f64 {
            // SAFETY: both types are 32 bytes of plain data.
            let v: [f64; 4] = unsafe { core::mem::transmute::<__m256d, [f64; 4]>(self.0) };
            v[k]
        }
        wrap_intrinsics!(F4, M4;
        arithmetic {
            plus = _mm256_add_pd, minus = _mm256_sub_pd, times = _mm256_mul_pd,
            over = _mm256_div_pd
        };
        // The predicates of SSE2's cmpgtpd, cmpltpd, cmplepd, cmpgepd (ordered: false for
        // a NaN lane) and cmpneqpd (unordered: true for a NaN lane).
        compare {
            gt = _mm256_cmp_pd::<_CMP_GT_OQ>, lt = _mm256_cmp_pd::<_CMP_LT_OQ>,
            le = _mm256_cmp_pd::<_CMP_LE_OQ>, ge = _mm256_cmp_pd::<_CMP_GE_OQ>,
            ne = _mm256_cmp_pd::<_CMP_NEQ_UQ>
        });
        #[inline(always)]
        pub fn sqrt(self) -> F4 {
            F4(unsafe { _mm256_sqrt_pd(self.0) })
        }
        /// [`super::Lanes::load_pairs`] in two loads and four shuffles (a gather of eight
        /// elements took 1.2 instructions per particle more in the disks' velocities).
        #[inline(always)]
        pub fn load_pairs(s: &[f64]) -> (F4, F4) {
            let s = &s[..8];
            let at = |k: usize| F4::gather(|m| s[k + m]);
            // x0 y0 x1 y1 and x2 y2 x3 y3 -> x0 y0 x2 y2 and x1 y1 x3 y3 -> the x and the y.
            let (a, b) = (at(0).0, at(4).0);
            unsafe {
                let (lo, hi) = (
                    _mm256_permute2f128_pd::<0x20>(a, b),
                    _mm256_permute2f128_pd::<0x31>(a, b),
                );
                (
                    F4(_mm256_unpacklo_pd(lo, hi)),
                    F4(_mm256_unpackhi_pd(lo, hi)),
                )
            }
        }
        #[inline(always)]
        pub fn negated(self) -> F4 {
            F4(unsafe { _mm256_xor_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        /// `a` in the lanes where `m` holds, `b` in the others (a mask lane is all ones or all
        /// zeros, so `blendvpd`'s test of its sign bit is the mask).
        #[inline(always)]
        pub fn select(m: M4, a: F4, b: F4) -> F4 {
            F4(unsafe { _mm256_blendv_pd(b.0, a.0, m.0) })
        }
        /// `vminpd`: (a < b ? a : b) per lane, NaN and signed zeros included.
        #[inline(always)]
        pub fn lesser(a: F4, b: F4) -> F4 {
            F4(unsafe { _mm256_min_pd(a.0, b.0) })
        }
        /// `vmaxpd`: (a > b ? a : b) per lane, NaN and signed zeros included.
        #[inline(always)]
        pub fn greater(a: F4, b: F4) -> F4 {
            F4(unsafe { _mm256_max_pd(a.0, b.0) })
        }
    }

    impl M4 {
        #[inline(always)]
        pub fn and(self, o: M4) -> M4 {
            M4(unsafe { _mm256_and_pd(self.0, o.0) })
        }
        #[inline(always)]
        pub fn complement(self) -> M4 {
            M4(unsafe { _mm256_xor_pd(self.0, _mm256_castsi256_pd(_mm256_set1_epi32(-1))) })
        }
        #[inline(always)]
        pub fn any(self) -> bool {
            unsafe { _mm256_movemask_pd(self.0) != 0 }
        }
    }
}

#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
pub(crate) use wide::{F4, M4};

/// Eight lanes (AVX-512F and DQ), made only in the step's AVX-512 pair loops, on a processor
/// checked for them (the same argument as for [`F4`]).
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
mod wider {
    use core::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub struct F8(__m512d);

    /// A lane mask: bit k for lane k.
    #[derive(Clone, Copy)]
    pub struct M8(__mmask8);

    // SAFETY (every block below): F8 exists only in the step's AVX-512 pair loops (the module
    // doc), the intrinsics need AVX-512F and DQ and access no memory.
    impl F8 {
        #[inline(always)]
        pub fn splat(a: f64) -> F8 {
            F8(unsafe { _mm512_set1_pd(a) })
        }
        #[inline(always)]
        pub fn gather(f: impl Fn(usize) -> f64) -> F8 {
            let v = [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)];
            F8(unsafe { _mm512_set_pd(v[7], v[6], v[5], v[4], v[3], v[2], v[1], v[0]) })
        }
        #[inline(always)]
        pub fn lane(self, k: usize) -> f64 {
            // SAFETY: both types are 64 bytes of plain data.
            let v: [f64; 8] = unsafe { core::mem::transmute::<__m512d, [f64; 8]>(self.0) };
            v[k]
        }
        wrap_intrinsics!(F8, M8;
        arithmetic {
            plus = _mm512_add_pd, minus = _mm512_sub_pd, times = _mm512_mul_pd,
            over = _mm512_div_pd
        };
        compare {
            gt = _mm512_cmp_pd_mask::<_CMP_GT_OQ>, lt = _mm512_cmp_pd_mask::<_CMP_LT_OQ>,
            le = _mm512_cmp_pd_mask::<_CMP_LE_OQ>, ge = _mm512_cmp_pd_mask::<_CMP_GE_OQ>,
            ne = _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>
        });
        #[inline(always)]
        pub fn sqrt(self) -> F8 {
            F8(unsafe { _mm512_sqrt_pd(self.0) })
        }
        /// [`super::Lanes::load_pairs`] in two loads and two two-source permutations.
        #[inline(always)]
        pub fn load_pairs(s: &[f64]) -> (F8, F8) {
            let s = &s[..16];
            let (a, b) = (F8::gather(|m| s[m]).0, F8::gather(|m| s[8 + m]).0);
            unsafe {
                let even = _mm512_set_epi64(14, 12, 10, 8, 6, 4, 2, 0);
                let odd = _mm512_set_epi64(15, 13, 11, 9, 7, 5, 3, 1);
                (
                    F8(_mm512_permutex2var_pd(a, even, b)),
                    F8(_mm512_permutex2var_pd(a, odd, b)),
                )
            }
        }
        #[inline(always)]
        pub fn negated(self) -> F8 {
            F8(unsafe { _mm512_xor_pd(_mm512_set1_pd(-0.0), self.0) })
        }
        /// `a` in the lanes where `m` holds, `b` in the others.
        #[inline(always)]
        pub fn select(m: M8, a: F8, b: F8) -> F8 {
            F8(unsafe { _mm512_mask_blend_pd(m.0, b.0, a.0) })
        }
        /// `vminpd`: (a < b ? a : b) per lane, NaN and signed zeros included.
        #[inline(always)]
        pub fn lesser(a: F8, b: F8) -> F8 {
            F8(unsafe { _mm512_min_pd(a.0, b.0) })
        }
        /// `vmaxpd`: (a > b ? a : b) per lane, NaN and signed zeros included.
        #[inline(always)]
        pub fn greater(a: F8, b: F8) -> F8 {
            F8(unsafe { _mm512_max_pd(a.0, b.0) })
        }
    }

    impl M8 {
        #[inline(always)]
        pub fn and(self, o: M8) -> M8 {
            M8(self.0 & o.0)
        }
        #[inline(always)]
        pub fn complement(self) -> M8 {
            M8(!self.0)
        }
        #[inline(always)]
        pub fn any(self) -> bool {
            self.0 != 0
        }
    }
}

#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
pub(crate) use wider::{F8, M8};

macro_rules! binary {
    ($t:ident, $trait:ident, $method:ident, $lane:ident) => {
        impl core::ops::$trait for $t {
            type Output = $t;
            #[inline(always)]
            fn $method(self, o: $t) -> $t {
                self.$lane(o)
            }
        }
    };
}

macro_rules! arithmetic {
    ($t:ident) => {
        binary!($t, Add, add, plus);
        binary!($t, Sub, sub, minus);
        binary!($t, Mul, mul, times);
        binary!($t, Div, div, over);
        impl core::ops::Neg for $t {
            type Output = $t;
            #[inline(always)]
            fn neg(self) -> $t {
                $t::negated(self)
            }
        }
    };
}

arithmetic!(F2);

#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
arithmetic!(F4);
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
lanes_from_inherent!(F4, M4, 4);
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
arithmetic!(F8);
#[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
lanes_from_inherent!(F8, M8, 8);

/// For the tests: runs `f::<F2>()` and, where this processor runs them ([`tests_run_f4`],
/// [`tests_run_f8`]), `f::<F4>()` and `f::<F8>()`, for a test written over [`Lanes`].
#[cfg(test)]
macro_rules! in_each_lane_type {
    ($f:ident) => {{
        $f::<crate::lanes::F2>();
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if crate::lanes::tests_run_f4() {
            $f::<crate::lanes::F4>();
        }
        #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
        if crate::lanes::tests_run_f8() {
            $f::<crate::lanes::F8>();
        }
    }};
}
#[cfg(test)]
pub(crate) use in_each_lane_type;

/// For the tests: whether this processor runs [`F4`] (the tests of F4 are skipped, and say so,
/// where it does not).
#[cfg(all(test, target_arch = "x86_64", not(feature = "soft-float")))]
pub(crate) fn tests_run_f4() -> bool {
    extern crate std;
    let yes = std::is_x86_feature_detected!("avx2");
    if !yes {
        std::eprintln!("SKIPPED: F4 needs AVX2, which this processor lacks");
    }
    yes
}

/// For the tests: whether this processor runs [`F8`] (AVX-512F and DQ; its tests are skipped,
/// and say so, where it does not).
#[cfg(all(test, target_arch = "x86_64", not(feature = "soft-float")))]
pub(crate) fn tests_run_f8() -> bool {
    extern crate std;
    let yes = std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512dq");
    if !yes {
        std::eprintln!("SKIPPED: F8 needs AVX-512F and DQ, which this processor lacks");
    }
    yes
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
                assert_eq!(x.gt(y).any(), a > b || b > a, "{a} {b}");
                assert_eq!(x.ne(x).any(), a.is_nan() || b.is_nan(), "{a} {b}");
                assert!(!x.gt(y).and(x.le(y)).any());
            }
        }
    }

    /// Pairs side by side read into lanes: the first lanes the even elements, the second the
    /// odd ones, at every offset (so unaligned too), NaN and signed zeros bit for bit.
    fn pairs_load_into_lanes_of<L: Lanes>() {
        let s = [
            1.0,
            -2.0,
            3.5,
            -0.0,
            f64::NAN,
            6.25,
            7e-300,
            -8.0,
            9.0,
            0.1,
            f64::INFINITY,
            12.0,
            -13.5,
            f64::NEG_INFINITY,
            1.5e300,
            -1e-310,
            17.0,
            0.0,
            -19.0,
            2.0f64.powi(-40),
        ];
        for at in 0..=s.len() - 2 * L::N {
            let (a, b) = L::load_pairs(&s[at..]);
            for k in 0..L::N {
                assert_eq!(a.lane(k).to_bits(), s[at + 2 * k].to_bits(), "{at} {k}");
                assert_eq!(b.lane(k).to_bits(), s[at + 2 * k + 1].to_bits(), "{at} {k}");
            }
        }
    }

    #[test]
    fn pairs_load_into_lanes() {
        in_each_lane_type!(pairs_load_into_lanes_of);
    }

    /// [`F4`] is four times the scalar operation, lane by lane (each lane a different pair of
    /// operands), as [`F2`] is twice: the AVX2 pair loop's bits; and [`F8`] eight times, the
    /// AVX-512 rods' loop's.
    #[test]
    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    fn four_and_eight_lanes_are_the_scalar_operations() {
        if tests_run_f4() {
            scalar_operations_in::<F4>();
        }
        if tests_run_f8() {
            scalar_operations_in::<F8>();
        }
    }

    #[cfg(all(target_arch = "x86_64", not(feature = "soft-float")))]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // the NaN lanes are the point
    fn scalar_operations_in<L: Lanes>() {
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
            f64::INFINITY,
        ];
        let m = vals.len();
        for s in 0..m {
            for t in 0..m {
                // Lane k: operands vals[(s + k) % m] and vals[(t + 3 k) % m].
                let a = |k: usize| vals[(s + k) % m];
                let b = |k: usize| vals[(t + 3 * k) % m];
                let (x, y) = (L::gather(a), L::gather(b));
                let same = |v: L, f: &dyn Fn(f64, f64) -> f64, what: &str| {
                    for k in 0..L::N {
                        let want = f(a(k), b(k));
                        assert_eq!(
                            v.lane(k).to_bits(),
                            want.to_bits(),
                            "{what}, lane {k}: {} {}",
                            a(k),
                            b(k)
                        );
                    }
                };
                same(x + y, &|p, q| p + q, "+");
                same(x - y, &|p, q| p - q, "-");
                same(x * y, &|p, q| p * q, "*");
                same(x / y, &|p, q| p / q, "/");
                same(x.sqrt(), &|p, _| libm::sqrt(p), "sqrt");
                same(-x, &|p, _| -p, "neg");
                same(L::splat(a(2)), &|_, _| a(2), "splat");
                let pick = |c: L::Mask| L::select(c, x, y);
                let sel = |c: bool, p: f64, q: f64| if c { p } else { q };
                same(pick(x.gt(y)), &|p, q| sel(p > q, p, q), ">");
                same(pick(x.lt(y)), &|p, q| sel(p < q, p, q), "<");
                same(pick(x.le(y)), &|p, q| sel(p <= q, p, q), "<=");
                same(pick(x.ge(y)), &|p, q| sel(p >= q, p, q), ">=");
                same(pick(x.ne(y)), &|p, q| sel(p != q, p, q), "!=");
                same(
                    pick(x.gt(y).complement()),
                    &|p, q| sel(!(p > q), p, q),
                    "!>",
                );
                same(pick(x.ge(y).and(x.le(y))), &|p, q| sel(p == q, p, q), "==");
                same(L::lesser(x, y), &|p, q| sel(p < q, p, q), "lesser");
                same(L::greater(x, y), &|p, q| sel(p > q, p, q), "greater");
                // any: some lane holds (one lane at a time, all, none).
                let lanes_gt = (0..L::N).filter(|&k| a(k) > b(k)).count();
                assert_eq!(x.gt(y).any(), lanes_gt > 0, "any of >");
                assert_eq!(
                    x.ne(x).any(),
                    (0..L::N).any(|k| a(k).is_nan()),
                    "any of NaN"
                );
                assert!(!x.gt(y).and(x.le(y)).any());
            }
        }
    }
}
