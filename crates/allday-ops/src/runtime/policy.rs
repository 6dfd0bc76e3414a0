//! Which CPU kernels the ops run: one typed value, [`KernelPolicy`], whose [`Default`] is
//! the measured choice, scoped to a closure on the calling thread with
//! [`KernelPolicy::scope`]; and the CPU's vector features, probed once ([`CpuFeatures`]).
//!
//! Nothing here reads the environment or changes a process-wide setting: two tests that
//! scope different policies on their own threads run the kernels each asked for. The
//! policy is read where an op is called (on the calling thread), so the work that op hands
//! to rayon's workers follows it; an op *called* from inside a rayon task runs under that
//! task's thread's scope (the default unless the task scoped one).
//!
//! ```
//! use allday_ops::{KernelPolicy, Preference, use_fused_kernels};
//! use candle_core::Device;
//!
//! assert!(use_fused_kernels(&Device::Cpu));
//! let composed = KernelPolicy { fused: false, ..KernelPolicy::default() };
//! assert!(!composed.scope(|| use_fused_kernels(&Device::Cpu)));
//! // Forcing the direct convolution everywhere it can run, for an A/B measurement:
//! let direct = KernelPolicy { direct_conv: Preference::Always, ..KernelPolicy::default() };
//! assert_eq!(direct.scope(KernelPolicy::current).direct_conv, Preference::Always);
//! assert_eq!(KernelPolicy::current(), KernelPolicy::default());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::cell::Cell;
use std::fmt;
use std::str::FromStr;
use std::sync::OnceLock;

use candle_core::Device;

/// A choice between two kernels that is either left to the measured rule or forced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Preference {
    /// Where it measured faster (docs/benchmarks.md has the measurements).
    #[default]
    Measured,
    /// Wherever it can run.
    Always,
    /// Nowhere.
    Never,
}

impl Preference {
    /// The forced answer, or `measured` when left to the rule.
    pub fn resolve(self, measured: bool) -> bool {
        match self {
            Preference::Measured => measured,
            Preference::Always => true,
            Preference::Never => false,
        }
    }
}

/// Which register tiles the direct convolution runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DirectIsa {
    /// The widest the CPU has (AVX-512, else AVX2 + FMA).
    #[default]
    Widest,
    /// AVX-512's; where the CPU lacks it the convolutions take im2col + GEMM.
    Avx512,
    /// AVX2's (e.g. to time them on an AVX-512 CPU); where the CPU lacks AVX2 + FMA the
    /// convolutions take im2col + GEMM.
    Avx2,
}

/// How the input gradient's GEMM lays out the patch gradient.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PatchGradLayout {
    /// Pixel-major where the weight is several times L2, channel-major below (measured).
    #[default]
    Measured,
    /// `[pixels, C k k]`, reading the weight by rows.
    PixelMajor,
    /// `[C k k, pixels]`, feeding the scatter directly.
    ChannelMajor,
}

/// The work of one im2col + GEMM tile of a convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTiling {
    /// Target elements of one tile's patch matrix (128 Ki: the measured default).
    pub elems: usize,
    /// The least output pixels of a tile (128).
    pub min_pixels: usize,
}

impl Default for ConvTiling {
    fn default() -> Self {
        ConvTiling { elems: 128 * 1024, min_pixels: 128 }
    }
}

/// Which CPU kernels the ops run. The default is the measured choice; the fields force
/// one kernel or another for tests (holding two kernels equal) and A/B timings. Results do
/// not depend on the policy beyond rounding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelPolicy {
    /// The fused CPU kernels (`true`) or the composed references from candle's own ops
    /// everywhere (`false`). Non-CPU devices always take the composed path.
    pub fused: bool,
    /// Where the direct convolution replaces im2col + GEMM (f32 only).
    pub direct_conv: Preference,
    /// Which register tiles the direct convolution runs.
    pub direct_isa: DirectIsa,
    /// The input gradient's patch layout.
    pub patch_grad_layout: PatchGradLayout,
    /// Whether [`crate::backward`] hands the fused convolutions' variable gradients over
    /// directly (`true`) or leaves them to candle's accumulation (`false`).
    pub direct_weight_grads: bool,
    /// The im2col + GEMM tile size.
    pub conv_tiling: ConvTiling,
}

impl Default for KernelPolicy {
    fn default() -> Self {
        KernelPolicy {
            fused: true,
            direct_conv: Preference::Measured,
            direct_isa: DirectIsa::Widest,
            patch_grad_layout: PatchGradLayout::Measured,
            direct_weight_grads: true,
            conv_tiling: ConvTiling::default(),
        }
    }
}

thread_local! {
    /// The policy scoped on this thread, if any.
    static SCOPED: Cell<Option<KernelPolicy>> = const { Cell::new(None) };
}

impl KernelPolicy {
    /// The composed references everywhere (the other fields do not matter then).
    pub fn composed() -> Self {
        KernelPolicy { fused: false, ..KernelPolicy::default() }
    }

    /// The policy ops called on this thread run under: the innermost [`KernelPolicy::scope`],
    /// else the default.
    pub fn current() -> KernelPolicy {
        SCOPED.with(Cell::get).unwrap_or_default()
    }

    /// Runs `f` with the ops it calls on this thread under `self`, then restores the
    /// previous policy, also if `f` panics.
    pub fn scope<R>(self, f: impl FnOnce() -> R) -> R {
        struct Restore(Option<KernelPolicy>);
        impl Drop for Restore {
            fn drop(&mut self) {
                SCOPED.with(|s| s.set(self.0));
            }
        }
        let _restore = Restore(SCOPED.with(|s| s.replace(Some(self))));
        f()
    }
}

/// Whether an op on `device` takes its fused kernel under the current policy: on the CPU
/// unless the policy asks for the composed references. The one check every dispatching
/// op makes.
pub fn use_fused_kernels(device: &Device) -> bool {
    device.is_cpu() && KernelPolicy::current().fused
}

/// An error parsing a [`KernelPolicy`] from text: the offending item and what was expected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParsePolicyError {
    /// The item (`key=value`) that could not be read.
    pub item: String,
    /// What the key accepts.
    pub expected: &'static str,
}

impl fmt::Display for ParsePolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "kernel policy: cannot read `{}`: expected {}", self.item, self.expected)
    }
}

impl std::error::Error for ParsePolicyError {}

/// The keys [`KernelPolicy::from_str`] accepts, with their values.
const POLICY_KEYS: &str = "fused=on|off, direct=auto|on|off, isa=auto|avx512|avx2, \
                           igrad=auto|pixel|channel, grads=direct|candle, tiling=ELEMS/PIXELS";

impl FromStr for KernelPolicy {
    type Err = ParsePolicyError;

    /// Reads comma-separated `key=value` items over the default, e.g.
    /// `direct=off,igrad=pixel` (the harnesses in `examples/` and `benches/` take these);
    /// the empty string is the default.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let mut policy = KernelPolicy::default();
        for item in text.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let bad = |expected| ParsePolicyError { item: item.to_string(), expected };
            let (key, value) = item.split_once('=').ok_or_else(|| bad(POLICY_KEYS))?;
            let preference = |value: &str| match value {
                "auto" => Some(Preference::Measured),
                "on" => Some(Preference::Always),
                "off" => Some(Preference::Never),
                _ => None,
            };
            match key.trim() {
                "fused" => {
                    policy.fused = match value {
                        "on" => true,
                        "off" => false,
                        _ => return Err(bad("fused=on|off")),
                    }
                }
                "direct" => policy.direct_conv = preference(value).ok_or_else(|| bad("direct=auto|on|off"))?,
                "isa" => {
                    policy.direct_isa = match value {
                        "auto" => DirectIsa::Widest,
                        "avx512" => DirectIsa::Avx512,
                        "avx2" => DirectIsa::Avx2,
                        _ => return Err(bad("isa=auto|avx512|avx2")),
                    }
                }
                "igrad" => {
                    policy.patch_grad_layout = match value {
                        "auto" => PatchGradLayout::Measured,
                        "pixel" => PatchGradLayout::PixelMajor,
                        "channel" => PatchGradLayout::ChannelMajor,
                        _ => return Err(bad("igrad=auto|pixel|channel")),
                    }
                }
                "grads" => {
                    policy.direct_weight_grads = match value {
                        "direct" => true,
                        "candle" => false,
                        _ => return Err(bad("grads=direct|candle")),
                    }
                }
                "tiling" => {
                    let parsed = value.split_once('/').and_then(|(e, p)| Some((e.parse().ok()?, p.parse().ok()?)));
                    match parsed {
                        Some((elems, min_pixels)) if elems > 0 && min_pixels > 0 => {
                            policy.conv_tiling = ConvTiling { elems, min_pixels }
                        }
                        _ => return Err(bad("tiling=ELEMS/PIXELS, both positive integers")),
                    }
                }
                _ => return Err(bad(POLICY_KEYS)),
            }
        }
        Ok(policy)
    }
}

/// The vector instruction sets of this CPU that the kernels use, probed once per process
/// (a fact about the machine, not a setting).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CpuFeatures {
    /// AVX-512F and AVX-512VL.
    pub avx512: bool,
    /// AVX2 and FMA.
    pub avx2_fma: bool,
}

impl CpuFeatures {
    /// This CPU's features (the probe runs on first use).
    pub fn detect() -> CpuFeatures {
        static PROBED: OnceLock<CpuFeatures> = OnceLock::new();
        *PROBED.get_or_init(|| {
            #[cfg(target_arch = "x86_64")]
            {
                CpuFeatures {
                    avx512: std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl"),
                    avx2_fma: std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                CpuFeatures { avx512: false, avx2_fma: false }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_nest_restore_and_stay_on_their_thread() {
        let outer = KernelPolicy { direct_conv: Preference::Never, ..KernelPolicy::default() };
        let inner = KernelPolicy::composed();
        outer.scope(|| {
            assert_eq!(KernelPolicy::current(), outer);
            inner.scope(|| assert_eq!(KernelPolicy::current(), inner));
            assert_eq!(KernelPolicy::current(), outer);
            // Another thread does not see this thread's scope.
            assert_eq!(std::thread::spawn(KernelPolicy::current).join().ok(), Some(KernelPolicy::default()));
        });
        assert_eq!(KernelPolicy::current(), KernelPolicy::default());
    }

    #[test]
    fn a_panic_inside_a_scope_restores_the_policy() {
        let caught = std::panic::catch_unwind(|| KernelPolicy::composed().scope(|| panic!("inside")));
        assert!(caught.is_err());
        assert_eq!(KernelPolicy::current(), KernelPolicy::default());
    }

    #[test]
    fn parses_every_key_and_names_the_bad_item() {
        let p: KernelPolicy = "fused=off, direct=on,isa=avx2,igrad=channel,grads=candle,tiling=1/1".parse().unwrap();
        assert_eq!(
            p,
            KernelPolicy {
                fused: false,
                direct_conv: Preference::Always,
                direct_isa: DirectIsa::Avx2,
                patch_grad_layout: PatchGradLayout::ChannelMajor,
                direct_weight_grads: false,
                conv_tiling: ConvTiling { elems: 1, min_pixels: 1 },
            }
        );
        assert_eq!("".parse::<KernelPolicy>(), Ok(KernelPolicy::default()));
        assert_eq!("direct=auto,isa=auto,igrad=auto".parse::<KernelPolicy>(), Ok(KernelPolicy::default()));
        for bad in ["direct=maybe", "speed=fast", "fused", "tiling=0/4", "tiling=12"] {
            let e = bad.parse::<KernelPolicy>().unwrap_err();
            assert_eq!(e.item, bad, "{bad}");
        }
    }

    #[test]
    fn preference_resolves_the_measured_rule_only_when_not_forced() {
        assert!(Preference::Measured.resolve(true) && !Preference::Measured.resolve(false));
        assert!(Preference::Always.resolve(false) && !Preference::Never.resolve(true));
    }
}
