//! The instruction set a run's step is compiled for: the portable baseline of the target, or
//! on x86_64 a second copy of the step compiled for AVX2, chosen when the processor has it.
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
}

/// Proof that the processor was checked for AVX2 (private field: made only in this module).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Detected(());

/// What `--isa` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IsaChoice {
    /// The best the processor has.
    Auto,
    Avx2,
    Baseline,
}

impl IsaChoice {
    /// The allowed values, for error messages and help texts.
    pub const ALLOWED: &'static str = "auto, avx2, baseline";

    pub fn parse(s: &str) -> Result<IsaChoice, String> {
        match s {
            "auto" => Ok(IsaChoice::Auto),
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
        if avx2_detected() {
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
            IsaChoice::Avx2 if avx2_detected() => Ok(Isa::Avx2(Detected(()))),
            IsaChoice::Avx2 => Err(format!(
                "--isa avx2: this processor ({}) does not run AVX2; the allowed values here are \
                 auto and baseline",
                std::env::consts::ARCH
            )),
        }
    }

    /// Whether the step runs the AVX2 copy.
    pub fn avx2(self) -> bool {
        matches!(self, Isa::Avx2(_))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_name_the_allowed_values() {
        assert_eq!(IsaChoice::parse("auto"), Ok(IsaChoice::Auto));
        assert_eq!(IsaChoice::parse("avx2"), Ok(IsaChoice::Avx2));
        assert_eq!(IsaChoice::parse("baseline"), Ok(IsaChoice::Baseline));
        let e = IsaChoice::parse("avx512").unwrap_err();
        assert!(
            e.contains("\"avx512\"") && e.contains("auto, avx2, baseline"),
            "{e}"
        );
        assert_eq!(Isa::choose(IsaChoice::Baseline), Ok(Isa::Baseline));
        // Auto is what the processor has; avx2 is refused exactly where auto does not pick it.
        let best = Isa::best();
        assert_eq!(Isa::choose(IsaChoice::Auto), Ok(best));
        match Isa::choose(IsaChoice::Avx2) {
            Ok(isa) => assert!(isa.avx2() && best.avx2()),
            Err(e) => assert!(!best.avx2() && e.contains("does not run AVX2"), "{e}"),
        }
    }
}
