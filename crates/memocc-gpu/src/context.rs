//! The device memocc runs on: its own headless one, or one a host application made.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::passes::PipelineCache;
use crate::readback::StagingPool;
use crate::{Error, Result};

/// How long a readback waits for the GPU before it reports a hang instead of blocking
/// forever (lavapipe on a loaded 2-core machine is the slowest device we meet).
pub const POLL_TIMEOUT: Duration = Duration::from_secs(120);

/// A wgpu device and queue, plus what is known about the adapter behind them, the
/// pipelines built on the device (each pass once, shared by every clone) and the pool
/// of staging buffers that readbacks reuse.
#[derive(Clone, Debug)]
pub struct Context {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// None when the host application handed us its device without the adapter.
    pub adapter_info: Option<wgpu::AdapterInfo>,
    pub(crate) pipelines: Arc<PipelineCache>,
    pub(crate) staging: Arc<StagingPool>,
    /// The first problem the device reported outside a call (see [`Context::watch_device`]).
    health: Arc<Mutex<Option<String>>>,
}

impl Context {
    /// Open a headless device: the adapter whose name contains `MEMOCC_ADAPTER`
    /// (case-insensitive) if set, else a real GPU, else a software one (llvmpipe).
    pub fn headless() -> Result<Context> {
        pollster::block_on(Self::headless_async(std::env::var("MEMOCC_ADAPTER").ok().as_deref()))
    }

    pub async fn headless_async(wanted: Option<&str>) -> Result<Context> {
        let adapter = pick_adapter(wanted).await?;
        let info = adapter.get_info();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("memocc"),
                // Big grids need big storage bindings: take what the adapter offers
                // rather than the 128/256 MiB defaults.
                required_limits: adapter.limits(),
                // Stage timing uses GPU timestamps where the adapter has them.
                required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
                ..Default::default()
            })
            .await
            .map_err(|source| Error::RequestDevice { adapter: info.name.clone(), source })?;
        let ctx = Context { device, queue, adapter_info: Some(info), pipelines: Default::default(), staging: Default::default(), health: Default::default() };
        ctx.watch_device();
        Ok(ctx)
    }

    /// Use a device that a host application (a renderer) created, so the map's
    /// buffers live next to its own and can be drawn without a readback.
    /// Enable `TIMESTAMP_QUERY` on it for GPU stage timing.
    /// The device's error handlers stay the host's: call [`Self::watch_device`] to have
    /// memocc's calls report a lost device as an error instead.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue) -> Context {
        Context { device, queue, adapter_info: None, pipelines: Default::default(), staging: Default::default(), health: Default::default() }
    }

    /// Say which adapter the host's device is on (`adapter.get_info()`), so that memocc
    /// can describe it and choose its software-adapter paths (passes.rs).
    pub fn with_adapter_info(mut self, info: wgpu::AdapterInfo) -> Context {
        self.adapter_info = Some(info);
        self
    }

    /// Watch the device: a device-lost callback and an uncaptured-error handler that
    /// record the first problem (wgpu's default handler panics), so that the next
    /// mapper call returns [`Error::DeviceLost`] with it. [`Self::headless`] does this.
    pub fn watch_device(&self) {
        let record = |health: &Arc<Mutex<Option<String>>>, problem: String| {
            let mut first = health.lock().unwrap_or_else(|e| e.into_inner());
            first.get_or_insert(problem);
        };
        let health = self.health.clone();
        self.device.set_device_lost_callback(move |reason, message| record(&health, format!("device lost ({reason:?}): {message}")));
        let health = self.health.clone();
        self.device.on_uncaptured_error(Arc::new(move |error: wgpu::Error| record(&health, format!("{error}"))));
    }

    /// Err once the device was lost or a command on it failed (watched devices only).
    pub fn check(&self) -> Result<()> {
        match self.health.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            Some(problem) => Err(Error::DeviceLost(problem.clone())),
            None => Ok(()),
        }
    }

    pub fn is_software(&self) -> bool {
        self.adapter_info.as_ref().is_some_and(|i| i.device_type == wgpu::DeviceType::Cpu)
    }

    /// Block until the queue is idle, with [`POLL_TIMEOUT`].
    pub fn wait(&self) -> Result<()> {
        self.device.poll(wgpu::PollType::Wait { submission_index: None, timeout: Some(POLL_TIMEOUT) })?;
        self.check()
    }

    /// One line a user can read: name, backend, device type.
    pub fn describe(&self) -> String {
        match &self.adapter_info {
            Some(i) => format!("{} ({:?}, {:?}{})", i.name, i.backend, i.device_type, if self.is_software() { ", software" } else { "" }),
            None => "device supplied by the host application".into(),
        }
    }
}

/// Every adapter wgpu can see on this machine.
pub async fn adapters() -> Vec<wgpu::Adapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    instance.enumerate_adapters(wgpu::Backends::all()).await
}

/// Real GPUs before software ones; Vulkan before the other backends of the same device.
fn preference(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    (kind, (info.backend != wgpu::Backend::Vulkan) as u8)
}

async fn pick_adapter(wanted: Option<&str>) -> Result<wgpu::Adapter> {
    let mut all = adapters().await;
    all.retain(|a| a.get_info().backend != wgpu::Backend::Noop);
    let names: Vec<String> = all.iter().map(|a| format!("{} ({:?})", a.get_info().name, a.get_info().backend)).collect();
    if let Some(wanted) = wanted.filter(|w| !w.is_empty()) {
        let needle = wanted.to_lowercase();
        return all
            .into_iter()
            .filter(|a| a.get_info().name.to_lowercase().contains(&needle))
            .min_by_key(|a| preference(&a.get_info()))
            .ok_or_else(|| Error::NoAdapter(format!("MEMOCC_ADAPTER={wanted} matches none of [{}]", names.join(", "))));
    }
    all.into_iter().min_by_key(|a| preference(&a.get_info())).ok_or_else(|| {
        Error::NoAdapter(
            "wgpu found no adapter; install a Vulkan driver (on Debian/Ubuntu without a GPU: apt-get install mesa-vulkan-drivers)".into(),
        )
    })
}
