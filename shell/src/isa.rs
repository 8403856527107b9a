//! The instruction set a run's step is compiled for: the portable baseline of the target, or
//! on x86_64 a second copy of the step compiled for AVX2, chosen when the processor has it;
//! with AVX-512 (F and DQ) as well, that copy's lane loops (the rods' listed pairs, the disks'
//! list entries, the velocities and the per-particle updates) take eight at a time instead of
//! four (the rest of the step is the AVX2 copy's).
//!
//! Both copies do the same IEEE operations in the same order (Rust never fuses a multiply and
//! an add by itself, and no copy enables FMA), so they give the same bits; AVX2 only packs more
//! of them per instruction and encodes them with three operands. `golden check --isa baseline`
//! and the tests check the bits of both.

use std::fmt;

/// The instruction set of the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// What the target guarantees (SSE2 on x86_64).
    Baseline,
    /// x86_64 with AVX2. Only made by [`Isa::choose`] (and [`Isa::best`]), which check the
    /// processor: the engine relies on that to run the AVX2 code.
    Avx2(Detected),
    /// The AVX2 copy with its lane loops in AVX-512 (x86_64 with AVX2, AVX-512F and
    /// AVX-512DQ; made only as [`Isa::Avx2`] is).
    Avx512(Detected),
}

/// Proof that the processor was checked for AVX2 (private field: made only in this module).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Detected(());

/// What `--isa` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IsaChoice {
    /// The best the processor has.
    Auto,
    Avx512,
    Avx2,
    Baseline,
}

impl IsaChoice {
    /// The allowed values, for error messages and help texts.
    pub const ALLOWED: &'static str = "auto, avx512, avx2, baseline";

    pub fn parse(s: &str) -> Result<IsaChoice, String> {
        match s {
            "auto" => Ok(IsaChoice::Auto),
            "avx512" => Ok(IsaChoice::Avx512),
            "avx2" => Ok(IsaChoice::Avx2),
            "baseline" => Ok(IsaChoice::Baseline),
            _ => Err(format!(
                "{s:?} is not an instruction set: the allowed values are {}",
                Self::ALLOWED
            )),
        }
    }
}

impl Isa {
    /// The best instruction set this processor runs.
    pub fn best() -> Isa {
        if avx512_detected() {
            Isa::Avx512(Detected(()))
        } else if avx2_detected() {
            Isa::Avx2(Detected(()))
        } else {
            Isa::Baseline
        }
    }

    /// The instruction set asked for, or an error naming what this processor lacks.
    pub fn choose(choice: IsaChoice) -> Result<Isa, String> {
        match choice {
            IsaChoice::Auto => Ok(Isa::best()),
            IsaChoice::Baseline => Ok(Isa::Baseline),
            IsaChoice::Avx512 if avx512_detected() => Ok(Isa::Avx512(Detected(()))),
            IsaChoice::Avx512 => Err(format!(
                "--isa avx512: this processor ({}) does not run AVX-512F and AVX-512DQ with \
                 AVX2; the allowed values here are auto, {}baseline",
                std::env::consts::ARCH,
                if avx2_detected() { "avx2 and " } else { "and " }
            )),
            IsaChoice::Avx2 if avx2_detected() => Ok(Isa::Avx2(Detected(()))),
            IsaChoice::Avx2 => Err(format!(
                "--isa avx2: this processor ({}) does not run AVX2; the allowed values here are \
                 auto and baseline",
                std::env::consts::ARCH
            )),
        }
    }

    /// Whether the step runs the AVX2 copy (also under [`Isa::Avx512`]).
    pub fn avx2(self) -> bool {
        matches!(self, Isa::Avx2(_) | Isa::Avx512(_))
    }

    /// Whether the step's lane loops run in AVX-512.
    pub fn avx512(self) -> bool {
        matches!(self, Isa::Avx512(_))
    }
}

impl Default for Isa {
    /// [`Isa::best`].
    fn default() -> Isa {
        Isa::best()
    }
}

impl fmt::Display for Isa {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Isa::Avx2(_) => f.write_str("avx2"),
            Isa::Avx512(_) => f.write_str("avx512"),
            Isa::Baseline if cfg!(target_arch = "x86_64") => f.write_str("baseline (sse2)"),
            Isa::Baseline => f.write_str("baseline"),
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn avx2_detected() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_detected() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
fn avx512_detected() -> bool {
    avx2_detected()
        && std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512dq")
}

#[cfg(not(target_arch = "x86_64"))]
fn avx512_detected() -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_name_the_allowed_values() {
        assert_eq!(IsaChoice::parse("auto"), Ok(IsaChoice::Auto));
        assert_eq!(IsaChoice::parse("avx2"), Ok(IsaChoice::Avx2));
        assert_eq!(IsaChoice::parse("baseline"), Ok(IsaChoice::Baseline));
        assert_eq!(IsaChoice::parse("avx512"), Ok(IsaChoice::Avx512));
        let e = IsaChoice::parse("avx-512").unwrap_err();
        assert!(
            e.contains("\"avx-512\"") && e.contains("auto, avx512, avx2, baseline"),
            "{e}"
        );
        assert_eq!(Isa::choose(IsaChoice::Baseline), Ok(Isa::Baseline));
        // Auto is what the processor has; avx2 is refused exactly where auto does not pick it.
        let best = Isa::best();
        assert_eq!(Isa::choose(IsaChoice::Auto), Ok(best));
        match Isa::choose(IsaChoice::Avx2) {
            Ok(isa) => assert!(isa.avx2() && !isa.avx512() && best.avx2()),
            Err(e) => assert!(!best.avx2() && e.contains("does not run AVX2"), "{e}"),
        }
        match Isa::choose(IsaChoice::Avx512) {
            Ok(isa) => assert!(isa.avx2() && isa.avx512() && best.avx512()),
            Err(e) => assert!(!best.avx512() && e.contains("does not run AVX-512F"), "{e}"),
        }
    }
}
