//! Vector kernels of the frequency loop, written so that LLVM vectorises them (AXPYs over
//! contiguous slices, fixed-width accumulators for dot products), and compiled for several
//! instruction sets: `dispatch!` picks AVX-512 or AVX2+FMA at run time when the CPU has them,
//! so a wheel built for generic x86-64 still uses them.

/// `y_re += a_re·x, y_im += a_im·x`: a complex scalar times a real vector.
#[inline(always)]
pub fn axpy_complex(x: &[f64], a_re: f64, a_im: f64, y_re: &mut [f64], y_im: &mut [f64]) {
    let n = x.len();
    let (y_re, y_im) = (&mut y_re[..n], &mut y_im[..n]);
    for i in 0..n {
        y_re[i] += a_re * x[i];
        y_im[i] += a_im * x[i];
    }
}

/// `(Σ x_i re_i, Σ x_i im_i)`: a real vector dotted with a complex one held as two slices.
#[inline(always)]
pub fn dot_complex(x: &[f64], re: &[f64], im: &[f64]) -> (f64, f64) {
    const W: usize = 8;
    let n = x.len();
    let (re, im) = (&re[..n], &im[..n]);
    let mut acc_re = [0.0; W];
    let mut acc_im = [0.0; W];
    let full = n / W * W;
    for c in (0..full).step_by(W) {
        for l in 0..W {
            acc_re[l] += x[c + l] * re[c + l];
            acc_im[l] += x[c + l] * im[c + l];
        }
    }
    let (mut s_re, mut s_im) = (0.0, 0.0);
    for i in full..n {
        s_re += x[i] * re[i];
        s_im += x[i] * im[i];
    }
    (s_re + acc_re.iter().sum::<f64>(), s_im + acc_im.iter().sum::<f64>())
}

/// Instruction sets the dispatched kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    Baseline,
    Avx2,
    Avx512,
}

/// The instruction set the dispatched kernels run with: the best the CPU has, or lower if the
/// environment variable `PTCOUPLING_SIMD` (`baseline`, `avx2`, `avx512`) asks for it (to test
/// or benchmark the other paths). Read once per process.
pub fn simd_level() -> SimdLevel {
    static LEVEL: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        let mut detected = SimdLevel::Baseline;
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512dq")
                && std::is_x86_feature_detected!("avx512vl")
            {
                detected = SimdLevel::Avx512;
            } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                detected = SimdLevel::Avx2;
            }
        }
        let forced = match std::env::var("PTCOUPLING_SIMD").as_deref() {
            Ok("baseline") => SimdLevel::Baseline,
            Ok("avx2") => SimdLevel::Avx2,
            _ => SimdLevel::Avx512,
        };
        detected.min(forced)
    })
}

/// Whether the AVX-512 kernels run (x86-64 only), for the hand-written kernels that exist
/// only at that level.
#[inline(always)]
pub(crate) fn avx512() -> bool {
    cfg!(target_arch = "x86_64") && simd_level() == SimdLevel::Avx512
}

pub fn simd_level_name() -> &'static str {
    match simd_level() {
        SimdLevel::Avx512 => "avx512",
        SimdLevel::Avx2 => "avx2+fma",
        SimdLevel::Baseline => "baseline",
    }
}

/// Defines `$name` calling `$body` (an `#[inline(always)]` function) compiled for AVX-512,
/// AVX2+FMA or the baseline, as [`simd_level`] says.
macro_rules! dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty => $body:path) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) -> $ret { $body($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) -> $ret { $body($($arg),*) }
                match $crate::simd::simd_level() {
                    // SAFETY: simd_level() only reports features the CPU has.
                    $crate::simd::SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    $crate::simd::SimdLevel::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::simd::SimdLevel::Baseline => {}
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_and_axpy_match_plain_loops() {
        let x: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin()).collect();
        let re: Vec<f64> = (0..37).map(|i| (i as f64 * 0.11).cos()).collect();
        let im: Vec<f64> = (0..37).map(|i| i as f64 * 0.01).collect();
        let (a, b) = dot_complex(&x, &re, &im);
        let ea: f64 = x.iter().zip(&re).map(|(p, q)| p * q).sum();
        let eb: f64 = x.iter().zip(&im).map(|(p, q)| p * q).sum();
        assert!((a - ea).abs() < 1e-13 && (b - eb).abs() < 1e-13);
        let (mut yr, mut yi) = (re.clone(), im.clone());
        axpy_complex(&x, 2.0, -3.0, &mut yr, &mut yi);
        for i in 0..37 {
            assert!((yr[i] - (re[i] + 2.0 * x[i])).abs() < 1e-15);
            assert!((yi[i] - (im[i] - 3.0 * x[i])).abs() < 1e-15);
        }
    }
}
