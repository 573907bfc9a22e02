//! The instruction sets the hot kernels run with: chosen once at run time, so that one release
//! binary runs on any x86-64 CPU and uses AVX2 where the CPU has it, with identical results.
//!
//! Each kernel is one body compiled twice (the x86-64 baseline, and x86-64-v3: AVX2, FMA, BMI,
//! SSE4.1 rounding). Rust never fuses a multiply and an add on its own and the rounding
//! instructions round as the library functions do, so both compile the same IEEE operations and
//! give the same bits; `QUATRACE_KERNEL=baseline` forces the baseline (tests compare the two).

use std::sync::OnceLock;

/// An instruction set a kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// x86-64 (SSE2) or any other target.
    Baseline,
    /// x86-64-v3: AVX2, FMA, BMI1/2, LZCNT, MOVBE, SSE4.1/4.2 (Haswell and later).
    X86V3,
}

impl Kernel {
    /// The kernel of this process: x86-64-v3 where the CPU has it, unless the environment variable
    /// `QUATRACE_KERNEL` is `baseline`. Any other value of it is ignored with a warning.
    pub fn detected() -> Kernel {
        static KERNEL: OnceLock<Kernel> = OnceLock::new();
        *KERNEL.get_or_init(|| {
            let requested = std::env::var_os("QUATRACE_KERNEL");
            let forced_baseline = requested.as_ref().is_some_and(|v| v == "baseline");
            if let Some(value) = requested.filter(|v| v != "baseline" && !v.is_empty()) {
                eprintln!(
                    "warning: QUATRACE_KERNEL={} is ignored (`baseline` is the only value it \
                     takes); using the kernel the CPU supports",
                    value.to_string_lossy()
                );
            }
            if !forced_baseline && has_x86_v3() {
                Kernel::X86V3
            } else {
                Kernel::Baseline
            }
        })
    }

    /// Its name, as `--stats` reports it.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Baseline => "baseline",
            Kernel::X86V3 => "x86-64-v3",
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn has_x86_v3() -> bool {
    is_x86_feature_detected!("avx2")
        && is_x86_feature_detected!("fma")
        && is_x86_feature_detected!("bmi1")
        && is_x86_feature_detected!("bmi2")
        && is_x86_feature_detected!("lzcnt")
        && is_x86_feature_detected!("movbe")
        && is_x86_feature_detected!("sse4.2")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_x86_v3() -> bool {
    false
}

/// Runs `body` compiled for [`Kernel::detected`]: `body` and whatever it inlines (mark the hot
/// callees `#[inline(always)]`) are compiled for each kernel.
#[inline(always)]
pub fn dispatch<R>(body: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if Kernel::detected() == Kernel::X86V3 {
        #[target_feature(enable = "avx,avx2,fma,bmi1,bmi2,lzcnt,movbe,popcnt,sse4.1,sse4.2")]
        unsafe fn x86_v3<R>(body: impl FnOnce() -> R) -> R {
            body()
        }
        // SAFETY: the CPU has every one of these features (`has_x86_v3`).
        return unsafe { x86_v3(body) };
    }
    body()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dispatch_runs_the_body_once() {
        let mut runs = 0;
        assert_eq!(
            dispatch(|| {
                runs += 1;
                7
            }),
            7
        );
        assert_eq!(runs, 1);
    }
}
