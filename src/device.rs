//! Where the networks run: `cpu` (the default), `cuda` or `cuda:N` — the `--device` flag
//! of every command that runs a network and the `run.device` configuration key. CUDA needs
//! a build with the `cuda` feature (docs/gpu.md); without it, or without a GPU, opening a
//! CUDA device is an error that says which of the two is missing.
//!
//! ```
//! use allday::device::DeviceSpec;
//!
//! let spec: DeviceSpec = "cuda:1".parse()?;
//! assert_eq!(spec, DeviceSpec::Cuda(1));
//! assert_eq!(spec.to_string(), "cuda:1");
//! assert!("tpu".parse::<DeviceSpec>().is_err());
//! assert!(DeviceSpec::Cpu.open()?.is_cpu());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use candle_core::Device;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Whether this build has candle's CUDA backend (the `cuda` feature).
pub const CUDA_BUILT: bool = cfg!(feature = "cuda");

/// A device named by the user, before it is opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceSpec {
    /// The CPU.
    #[default]
    Cpu,
    /// The CUDA GPU of this ordinal (`cuda` is `cuda:0`).
    Cuda(usize),
}

/// Why a device cannot be named or opened.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The text names no device.
    #[error("`{text}` is not a device: expected cpu, cuda or cuda:N")]
    Unknown {
        /// What was given.
        text: String,
    },
    /// A CUDA device was asked of a build without the `cuda` feature.
    #[error(
        "device {spec}: this build has no CUDA support; build with `--features cuda` \
         (scripts/check-cuda.sh, docs/gpu.md)"
    )]
    NotBuilt {
        /// The device asked for.
        spec: DeviceSpec,
    },
    /// The CUDA build found no usable GPU of that ordinal (no driver, no GPU, a bad ordinal).
    #[error("device {spec}: CUDA device {ordinal} cannot be opened (is there a GPU and its driver?)")]
    Unavailable {
        /// The device asked for.
        spec: DeviceSpec,
        /// Its ordinal.
        ordinal: usize,
        /// candle's (the driver's) error.
        #[source]
        source: candle_core::Error,
    },
}

impl DeviceSpec {
    /// Opens the device: the CPU always; a CUDA device only in a `cuda` build with that GPU.
    pub fn open(self) -> Result<Device, DeviceError> {
        match self {
            DeviceSpec::Cpu => Ok(Device::Cpu),
            DeviceSpec::Cuda(ordinal) if CUDA_BUILT => {
                Device::new_cuda(ordinal).map_err(|source| DeviceError::Unavailable { spec: self, ordinal, source })
            }
            DeviceSpec::Cuda(_) => Err(DeviceError::NotBuilt { spec: self }),
        }
    }
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Cpu => f.write_str("cpu"),
            DeviceSpec::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl FromStr for DeviceSpec {
    type Err = DeviceError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let unknown = || DeviceError::Unknown { text: text.to_string() };
        match text.trim() {
            "cpu" => Ok(DeviceSpec::Cpu),
            "cuda" => Ok(DeviceSpec::Cuda(0)),
            other => {
                let ordinal = other.strip_prefix("cuda:").ok_or_else(unknown)?;
                ordinal.parse().map(DeviceSpec::Cuda).map_err(|_| unknown())
            }
        }
    }
}

impl TryFrom<String> for DeviceSpec {
    type Error = DeviceError;

    fn try_from(text: String) -> Result<Self, Self::Error> {
        text.parse()
    }
}

impl From<DeviceSpec> for String {
    fn from(spec: DeviceSpec) -> String {
        spec.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print_back() {
        for (text, spec) in [("cpu", DeviceSpec::Cpu), ("cuda:0", DeviceSpec::Cuda(0)), ("cuda:3", DeviceSpec::Cuda(3))]
        {
            assert_eq!(text.parse::<DeviceSpec>().unwrap(), spec);
            assert_eq!(spec.to_string(), text);
        }
        assert_eq!("cuda".parse::<DeviceSpec>().unwrap(), DeviceSpec::Cuda(0));
    }

    #[test]
    fn other_names_are_refused_with_the_text() {
        for text in ["gpu", "cuda:", "cuda:x", "cuda:-1", "CPU", "metal"] {
            match text.parse::<DeviceSpec>() {
                Err(DeviceError::Unknown { text: t }) => assert_eq!(t, text),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_cpu_build_refuses_cuda_and_says_how_to_get_it() {
        let err = DeviceSpec::Cuda(1).open().unwrap_err();
        assert!(matches!(err, DeviceError::NotBuilt { spec: DeviceSpec::Cuda(1) }), "{err:?}");
        assert!(err.to_string().contains("--features cuda"), "{err}");
    }

    #[test]
    fn the_key_reads_from_toml_as_text() {
        #[derive(Deserialize)]
        struct Run {
            device: DeviceSpec,
        }
        let run: Run = toml::from_str("device = \"cuda:2\"").unwrap();
        assert_eq!(run.device, DeviceSpec::Cuda(2));
        assert!(toml::from_str::<Run>("device = \"npu\"").is_err());
    }
}
