//! Which burn device(s) a command runs on, chosen at run time.
//!
//! Grammar of a device list (`--device`): one or more comma-separated entries, each
//! - `cpu`: burn-flex on the host (always built; the CPU fast paths of this crate apply here);
//! - `cuda` / `cuda:N`: CUDA device N (default 0), cargo feature `cuda`;
//! - `wgpu`, `vulkan`, `metal`, optionally followed by an adapter: `:N` (discrete GPU N),
//!   `:discrete[:N]`, `:integrated[:N]`, `:virtual[:N]` or `:cpu` (a software adapter such as
//!   Mesa's lavapipe); without one, the adapter wgpu rates best. `wgpu` lets wgpu pick the graphics
//!   API (Vulkan, Metal, DX12) and compiles WGSL; `vulkan` pins Vulkan with SPIR-V shaders; `metal`
//!   pins Metal with MSL shaders. Cargo features `wgpu`, `vulkan`, `metal`.
//!
//! A list names devices of one backend, each once; its first entry is the main device (where
//! the optimiser runs in data-parallel training). Parsing succeeds for every backend; asking a
//! binary for a device of a backend it was built without is [`DeviceError::NotBuilt`], which
//! says which backends this binary has.

use std::fmt;
use std::str::FromStr;

use burn::prelude::Device;
#[cfg(any(feature = "wgpu", feature = "vulkan", feature = "metal"))]
use burn::tensor::DeviceKind;

/// What can go wrong naming or opening a device.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The text is not a device list of the grammar in the module docs.
    #[error("device {spec:?}: {reason} (expected cpu, cuda[:N], wgpu[:ADAPTER], vulkan[:ADAPTER] or metal[:ADAPTER], comma-separated for several)")]
    Syntax { spec: String, reason: String },
    /// The backend exists but this binary was compiled without it.
    #[error("device {spec}: this binary was built without the {backend} backend (rebuild with `--features {backend}`); it has: {built}")]
    NotBuilt { spec: String, backend: &'static str, built: String },
    /// The backend is built but the device did not come up (no driver, no such adapter/index).
    #[error("device {spec}: could not be opened: {reason}")]
    Unavailable { spec: String, reason: String },
    /// A command that runs on one device was given several.
    #[error("device list {spec}: {what} runs on one device; give one (several devices are for `train`)")]
    NotSingle { spec: String, what: String },
}

/// The backends a device can be on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// burn-flex on the host.
    Cpu,
    Cuda,
    Wgpu,
    Vulkan,
    Metal,
}

impl Backend {
    /// Its name in a spec, which is also its cargo feature (except `cpu`, always built).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Cuda => "cuda",
            Backend::Wgpu => "wgpu",
            Backend::Vulkan => "vulkan",
            Backend::Metal => "metal",
        }
    }

    /// Whether this binary was compiled with the backend.
    pub fn is_built(self) -> bool {
        match self {
            Backend::Cpu => true,
            Backend::Cuda => cfg!(feature = "cuda"),
            Backend::Wgpu => cfg!(feature = "wgpu"),
            Backend::Vulkan => cfg!(feature = "vulkan"),
            Backend::Metal => cfg!(feature = "metal"),
        }
    }

    /// Every backend this binary was compiled with, in spec order.
    pub fn built() -> Vec<Backend> {
        [Backend::Cpu, Backend::Cuda, Backend::Wgpu, Backend::Vulkan, Backend::Metal].into_iter().filter(|b| b.is_built()).collect()
    }

    fn built_names() -> String {
        Self::built().iter().map(|b| b.name()).collect::<Vec<_>>().join(", ")
    }
}

/// The adapter of a wgpu-family device (wgpu's own classification of the machine's adapters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Adapter {
    /// The adapter wgpu rates best (a high-power GPU first; `CUBECL_WGPU_DEFAULT_DEVICE` overrides).
    Best,
    Discrete(usize),
    Integrated(usize),
    Virtual(usize),
    /// A software adapter (lavapipe, llvmpipe, WARP).
    Software,
}

/// One device of a `--device` list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceSpec {
    Cpu,
    Cuda(usize),
    Wgpu(Adapter),
    Vulkan(Adapter),
    Metal(Adapter),
}

impl DeviceSpec {
    pub fn backend(&self) -> Backend {
        match self {
            DeviceSpec::Cpu => Backend::Cpu,
            DeviceSpec::Cuda(_) => Backend::Cuda,
            DeviceSpec::Wgpu(_) => Backend::Wgpu,
            DeviceSpec::Vulkan(_) => Backend::Vulkan,
            DeviceSpec::Metal(_) => Backend::Metal,
        }
    }

    /// The burn device (plain, without autodiff). Creating it does not touch the hardware; the
    /// first tensor operation does (see [`DeviceSpec::open`]).
    pub fn device(&self) -> Result<Device, DeviceError> {
        let backend = self.backend();
        if !backend.is_built() {
            return Err(DeviceError::NotBuilt { spec: self.to_string(), backend: backend.name(), built: Backend::built_names() });
        }
        Ok(match *self {
            DeviceSpec::Cpu => Device::flex(),
            #[cfg(feature = "cuda")]
            DeviceSpec::Cuda(i) => Device::cuda(i),
            #[cfg(feature = "wgpu")]
            DeviceSpec::Wgpu(a) => Device::wgpu(kind(a)),
            #[cfg(feature = "vulkan")]
            DeviceSpec::Vulkan(a) => Device::vulkan(kind(a)),
            #[cfg(feature = "metal")]
            DeviceSpec::Metal(a) => Device::metal(kind(a)),
            #[allow(unreachable_patterns)]
            _ => unreachable!("is_built() covers every backend compiled out"),
        })
    }

    /// [`DeviceSpec::device`], then a round trip of a small tensor, so that a missing driver or
    /// adapter is an error here rather than a panic inside the first network call.
    pub fn open(&self) -> Result<Device, DeviceError> {
        let device = self.device()?;
        if *self == DeviceSpec::Cpu {
            return Ok(device);
        }
        probe(&device).map_err(|reason| DeviceError::Unavailable { spec: self.to_string(), reason })?;
        Ok(device)
    }
}

#[cfg(any(feature = "wgpu", feature = "vulkan", feature = "metal"))]
fn kind(a: Adapter) -> DeviceKind {
    match a {
        Adapter::Best => DeviceKind::DefaultDevice,
        Adapter::Discrete(i) => DeviceKind::DiscreteGpu(i),
        Adapter::Integrated(i) => DeviceKind::IntegratedGpu(i),
        Adapter::Virtual(i) => DeviceKind::VirtualGpu(i),
        Adapter::Software => DeviceKind::Cpu,
    }
}

/// Upload, compute and read back `[1, 2, 3] · 2` on `device`; the backends report a missing
/// driver or adapter by panicking, which is caught here (with the panic message silenced) and
/// returned as the reason.
fn probe(device: &Device) -> Result<(), String> {
    use burn::prelude::Tensor;
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let t = Tensor::<1>::from_floats([1.0, 2.0, 3.0], device) * 2.0;
        t.into_data().try_to_vec::<f32>().map_err(|e| format!("{e:?}"))
    }));
    std::panic::set_hook(hook);
    match r {
        Ok(Ok(v)) if v == [2.0, 4.0, 6.0] => Ok(()),
        Ok(Ok(v)) => Err(format!("a test computation gave {v:?} instead of [2, 4, 6]")),
        Ok(Err(e)) => Err(e),
        Err(p) => Err(p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend panicked".into())),
    }
}

fn syntax(spec: &str, reason: impl Into<String>) -> DeviceError {
    DeviceError::Syntax { spec: spec.to_string(), reason: reason.into() }
}

fn index(spec: &str, s: &str) -> Result<usize, DeviceError> {
    s.parse::<usize>().map_err(|_| syntax(spec, format!("{s:?} is not a device index")))
}

fn adapter(spec: &str, parts: &[&str]) -> Result<Adapter, DeviceError> {
    let at = |p: Option<&&str>| p.map_or(Ok(0), |s| index(spec, s));
    let a = match parts {
        [] => Adapter::Best,
        [n] if n.chars().all(|c| c.is_ascii_digit()) => Adapter::Discrete(index(spec, n)?),
        ["cpu"] => Adapter::Software,
        [k, rest @ ..] if rest.len() <= 1 => match *k {
            "discrete" => Adapter::Discrete(at(rest.first())?),
            "integrated" => Adapter::Integrated(at(rest.first())?),
            "virtual" => Adapter::Virtual(at(rest.first())?),
            other => return Err(syntax(spec, format!("unknown adapter {other:?} (N, discrete[:N], integrated[:N], virtual[:N] or cpu)"))),
        },
        _ => return Err(syntax(spec, "too many ':' parts")),
    };
    Ok(a)
}

impl FromStr for DeviceSpec {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, DeviceError> {
        let t = s.trim().to_ascii_lowercase();
        if t.is_empty() {
            return Err(syntax(s, "empty device name"));
        }
        let parts: Vec<&str> = t.split(':').collect();
        let (name, rest) = (parts[0], &parts[1..]);
        match name {
            "cpu" if rest.is_empty() => Ok(DeviceSpec::Cpu),
            "cpu" => Err(syntax(s, "cpu takes no index (burn-flex uses every core)")),
            "cuda" => match rest {
                [] => Ok(DeviceSpec::Cuda(0)),
                [n] => Ok(DeviceSpec::Cuda(index(s, n)?)),
                _ => Err(syntax(s, "too many ':' parts")),
            },
            "wgpu" => Ok(DeviceSpec::Wgpu(adapter(s, rest)?)),
            "vulkan" => Ok(DeviceSpec::Vulkan(adapter(s, rest)?)),
            "metal" => Ok(DeviceSpec::Metal(adapter(s, rest)?)),
            other => Err(syntax(s, format!("unknown backend {other:?}"))),
        }
    }
}

fn fmt_adapter(f: &mut fmt::Formatter<'_>, name: &str, a: Adapter) -> fmt::Result {
    match a {
        Adapter::Best => write!(f, "{name}"),
        Adapter::Discrete(i) => write!(f, "{name}:{i}"),
        Adapter::Integrated(i) => write!(f, "{name}:integrated:{i}"),
        Adapter::Virtual(i) => write!(f, "{name}:virtual:{i}"),
        Adapter::Software => write!(f, "{name}:cpu"),
    }
}

impl fmt::Display for DeviceSpec {
    /// The canonical spelling, which parses back to the same spec.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DeviceSpec::Cpu => write!(f, "cpu"),
            DeviceSpec::Cuda(i) => write!(f, "cuda:{i}"),
            DeviceSpec::Wgpu(a) => fmt_adapter(f, "wgpu", a),
            DeviceSpec::Vulkan(a) => fmt_adapter(f, "vulkan", a),
            DeviceSpec::Metal(a) => fmt_adapter(f, "metal", a),
        }
    }
}

/// A `--device` value: one or more devices of one backend, the first being the main one.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct DeviceList(Vec<DeviceSpec>);

impl DeviceList {
    /// A list of the given specs (at least one, one backend, no repeats).
    pub fn new(specs: Vec<DeviceSpec>) -> Result<Self, DeviceError> {
        let text = specs.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",");
        let Some(first) = specs.first() else {
            return Err(syntax(&text, "no device given"));
        };
        if let Some(other) = specs.iter().find(|s| s.backend() != first.backend()) {
            return Err(syntax(&text, format!("{first} and {other} are on different backends; a list names devices of one backend")));
        }
        for (i, s) in specs.iter().enumerate() {
            if specs[..i].contains(s) {
                return Err(syntax(&text, format!("{s} is named twice")));
            }
        }
        Ok(Self(specs))
    }

    /// The host CPU (burn-flex) alone: every command's default.
    pub fn cpu() -> Self {
        Self(vec![DeviceSpec::Cpu])
    }

    pub fn specs(&self) -> &[DeviceSpec] {
        &self.0
    }

    pub fn main(&self) -> DeviceSpec {
        self.0[0]
    }

    /// The one device of a command that runs on one (`what` names the command in the error).
    pub fn single(&self, what: &str) -> Result<DeviceSpec, DeviceError> {
        match self.0.as_slice() {
            [one] => Ok(*one),
            _ => Err(DeviceError::NotSingle { spec: self.to_string(), what: what.to_string() }),
        }
    }

    /// Every device, opened and checked ([`DeviceSpec::open`]), in list order.
    pub fn open(&self) -> Result<Vec<Device>, DeviceError> {
        self.0.iter().map(DeviceSpec::open).collect()
    }
}

impl Default for DeviceList {
    fn default() -> Self {
        Self::cpu()
    }
}

impl FromStr for DeviceList {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, DeviceError> {
        let specs = s.split(',').map(DeviceSpec::from_str).collect::<Result<Vec<_>, _>>()?;
        Self::new(specs).map_err(|e| match e {
            DeviceError::Syntax { reason, .. } => syntax(s, reason),
            other => other,
        })
    }
}

impl fmt::Display for DeviceList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ",")?;
            }
            write!(f, "{s}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print_back() {
        let cases = [
            ("cpu", DeviceSpec::Cpu, "cpu"),
            (" CPU ", DeviceSpec::Cpu, "cpu"),
            ("cuda", DeviceSpec::Cuda(0), "cuda:0"),
            ("cuda:3", DeviceSpec::Cuda(3), "cuda:3"),
            ("wgpu", DeviceSpec::Wgpu(Adapter::Best), "wgpu"),
            ("wgpu:1", DeviceSpec::Wgpu(Adapter::Discrete(1)), "wgpu:1"),
            ("wgpu:discrete", DeviceSpec::Wgpu(Adapter::Discrete(0)), "wgpu:0"),
            ("wgpu:integrated", DeviceSpec::Wgpu(Adapter::Integrated(0)), "wgpu:integrated:0"),
            ("vulkan:virtual:2", DeviceSpec::Vulkan(Adapter::Virtual(2)), "vulkan:virtual:2"),
            ("wgpu:cpu", DeviceSpec::Wgpu(Adapter::Software), "wgpu:cpu"),
            ("metal", DeviceSpec::Metal(Adapter::Best), "metal"),
        ];
        for (text, spec, canon) in cases {
            let got: DeviceSpec = text.parse().unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(got, spec, "{text}");
            assert_eq!(got.to_string(), canon);
            assert_eq!(canon.parse::<DeviceSpec>().unwrap(), spec, "{canon} parses back");
        }
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        for (text, needle) in [
            ("", "empty"),
            ("gpu", "unknown backend \"gpu\""),
            ("cuda:x", "\"x\" is not a device index"),
            ("cuda:0:1", "too many"),
            ("cpu:1", "takes no index"),
            ("wgpu:fast", "unknown adapter \"fast\""),
            ("wgpu:integrated:1:2", "too many"),
        ] {
            let e = text.parse::<DeviceSpec>().unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
            assert!(e.contains("expected cpu, cuda[:N]"), "{text:?}: {e}");
        }
    }

    #[test]
    fn lists_are_one_backend_without_repeats() {
        let l: DeviceList = "cuda:0,cuda:1".parse().unwrap();
        assert_eq!(l.specs(), &[DeviceSpec::Cuda(0), DeviceSpec::Cuda(1)]);
        assert_eq!(l.main(), DeviceSpec::Cuda(0));
        assert_eq!(l.to_string(), "cuda:0,cuda:1");
        assert_eq!(l.to_string().parse::<DeviceList>().unwrap(), l);
        let e = "cuda:0,wgpu".parse::<DeviceList>().unwrap_err().to_string();
        assert!(e.contains("different backends") && e.contains("cuda:0,wgpu"), "{e}");
        let e = "cuda:1,cuda:1".parse::<DeviceList>().unwrap_err().to_string();
        assert!(e.contains("named twice"), "{e}");
        let e = "cuda:0,".parse::<DeviceList>().unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        let e = l.single("generate").unwrap_err().to_string();
        assert!(e.contains("generate runs on one device"), "{e}");
        assert_eq!("cpu".parse::<DeviceList>().unwrap().single("generate").unwrap(), DeviceSpec::Cpu);
        assert_eq!(DeviceList::default(), DeviceList::cpu());
    }

    #[test]
    fn cpu_opens_and_missing_backends_are_named() {
        let d = DeviceSpec::Cpu.open().unwrap();
        assert_eq!(d, Device::flex());
        assert!(Backend::built().contains(&Backend::Cpu));
        for spec in
            [DeviceSpec::Cuda(0), DeviceSpec::Wgpu(Adapter::Best), DeviceSpec::Vulkan(Adapter::Best), DeviceSpec::Metal(Adapter::Best)]
        {
            if spec.backend().is_built() {
                continue;
            }
            let e = spec.open().unwrap_err();
            assert!(matches!(e, DeviceError::NotBuilt { .. }), "{e}");
            let msg = e.to_string();
            let name = spec.backend().name();
            assert!(msg.contains(&format!("without the {name} backend")) && msg.contains(&format!("--features {name}")), "{msg}");
            assert!(msg.contains("it has: cpu"), "{msg}");
        }
    }
}
