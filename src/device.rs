//! Where tensors live, as users name it: `cpu`, `cuda`, `cuda:N` or `auto`, resolved once per
//! process against what libtorch sees. Everything below that point — the policy network, the
//! sampler, the trainer, the proxy — takes its device from its variables or its inputs, never
//! from a constant.

use std::fmt;
use std::str::FromStr;

use tch::{Cuda, Device, Tensor};

/// A device as asked for, before it is checked against the machine.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum DeviceChoice {
    #[default]
    Cpu,
    /// The first GPU (`cuda`) or a given one (`cuda:N`).
    Cuda(usize),
    /// The first GPU when libtorch sees one, else the CPU.
    Auto,
}

/// Why a device cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    #[error("unknown device {0:?}: use cpu, cuda, cuda:N or auto")]
    Unknown(String),
    #[error(
        "device {asked}: libtorch sees no CUDA device on this machine (no GPU, no driver, or the \
         CPU-only libtorch: scripts/bootstrap.sh installs the CUDA build where nvidia-smi works); \
         use --device cpu or auto"
    )]
    NoCuda { asked: String },
    #[error("device cuda:{index}: libtorch sees {count} CUDA device(s), cuda:0 to cuda:{last}", last = count.saturating_sub(1))]
    NoSuchGpu { index: usize, count: usize },
}

impl FromStr for DeviceChoice {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, DeviceError> {
        match s {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" => Ok(DeviceChoice::Cuda(0)),
            "auto" => Ok(DeviceChoice::Auto),
            _ => s
                .strip_prefix("cuda:")
                .filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
                .and_then(|n| n.parse().ok())
                .map(DeviceChoice::Cuda)
                .ok_or_else(|| DeviceError::Unknown(s.to_owned())),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceChoice::Cpu => f.write_str("cpu"),
            DeviceChoice::Cuda(n) => write!(f, "cuda:{n}"),
            DeviceChoice::Auto => f.write_str("auto"),
        }
    }
}

impl DeviceChoice {
    /// The device on this machine, given how many CUDA devices libtorch sees.
    pub fn resolve_with(self, cuda_devices: usize) -> Result<Device, DeviceError> {
        match self {
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Auto if cuda_devices > 0 => Ok(Device::Cuda(0)),
            DeviceChoice::Auto => Ok(Device::Cpu),
            DeviceChoice::Cuda(_) if cuda_devices == 0 => Err(DeviceError::NoCuda {
                asked: self.to_string(),
            }),
            DeviceChoice::Cuda(index) if index >= cuda_devices => Err(DeviceError::NoSuchGpu {
                index,
                count: cuda_devices,
            }),
            DeviceChoice::Cuda(index) => Ok(Device::Cuda(index)),
        }
    }

    /// The device on this machine.
    pub fn resolve(self) -> Result<Device, DeviceError> {
        let count = if Cuda::is_available() {
            Cuda::device_count().max(0) as usize
        } else {
            0
        };
        self.resolve_with(count)
    }
}

/// The tensor's values in host memory, where Rust reads them (no copy for a CPU tensor).
pub fn to_host(t: &Tensor) -> Tensor {
    t.to_device(Device::Cpu)
}

/// Whether tensors on `device` live in host memory, where Rust may read and write them through
/// their data pointers.
pub fn is_host(device: Device) -> bool {
    device == Device::Cpu
}

/// A device as users write it (`cpu`, `cuda:0`).
pub fn device_name(device: Device) -> String {
    match device {
        Device::Cuda(n) => format!("cuda:{n}"),
        other => format!("{other:?}").to_lowercase(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_resolve_or_say_why_not() {
        for (text, choice) in [
            ("cpu", DeviceChoice::Cpu),
            ("cuda", DeviceChoice::Cuda(0)),
            ("cuda:3", DeviceChoice::Cuda(3)),
            ("auto", DeviceChoice::Auto),
        ] {
            assert_eq!(text.parse::<DeviceChoice>(), Ok(choice));
        }
        for bad in [
            "gpu", "cuda:", "cuda:x", "cuda:-1", "cuda:+1", "CPU", " cpu",
        ] {
            let err = bad.parse::<DeviceChoice>().unwrap_err();
            assert!(
                err.to_string().contains("cpu, cuda, cuda:N or auto"),
                "{err}"
            );
        }
        assert_eq!(DeviceChoice::Auto.resolve_with(0), Ok(Device::Cpu));
        assert_eq!(DeviceChoice::Auto.resolve_with(2), Ok(Device::Cuda(0)));
        assert_eq!(DeviceChoice::Cuda(1).resolve_with(2), Ok(Device::Cuda(1)));
        let none = DeviceChoice::Cuda(0)
            .resolve_with(0)
            .unwrap_err()
            .to_string();
        assert!(
            none.contains("no CUDA device") && none.contains("--device cpu"),
            "{none}"
        );
        let beyond = DeviceChoice::Cuda(2)
            .resolve_with(2)
            .unwrap_err()
            .to_string();
        assert!(beyond.contains("cuda:0 to cuda:1"), "{beyond}");
        assert_eq!(device_name(Device::Cuda(1)), "cuda:1");
        assert_eq!(device_name(Device::Cpu), "cpu");
        assert!(is_host(Device::Cpu) && !is_host(Device::Cuda(0)) && !is_host(Device::Mps));
    }
}
