//! GPU timestamps around compute passes, where the adapter has `TIMESTAMP_QUERY`: each
//! timed pass writes a begin and an end stamp, one resolve and one readback per frame
//! turn them into durations. (On lavapipe the stamps are CPU wall time.)

use std::time::Duration;

use crate::readback::read;
use crate::{Context, Result};

pub(crate) struct PassTimer {
    queries: wgpu::QuerySet,
    resolved: wgpu::Buffer,
    capacity: u32,
    /// The label of each timed pass, in recording order.
    pub labels: Vec<&'static str>,
}

impl PassTimer {
    /// None where the device was opened without timestamp queries.
    pub fn new(ctx: &Context, passes: u32) -> Option<PassTimer> {
        if !ctx.device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let capacity = 2 * passes;
        let queries = ctx.device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("pass timestamps"), ty: wgpu::QueryType::Timestamp, count: capacity });
        let resolved = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("resolved timestamps"),
            size: capacity as u64 * 8,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Some(PassTimer { queries, resolved, capacity, labels: Vec::new() })
    }

    /// Stamps for the next pass, labelled for [`Self::finish`].
    pub fn next(&mut self, label: &'static str) -> wgpu::ComputePassTimestampWrites<'_> {
        let i = 2 * self.labels.len() as u32;
        assert!(i < self.capacity, "more timed passes than the timer was made for");
        self.labels.push(label);
        wgpu::ComputePassTimestampWrites { query_set: &self.queries, beginning_of_pass_write_index: Some(i), end_of_pass_write_index: Some(i + 1) }
    }

    /// Resolve into `encoder`, to be read by [`Self::durations`] after its submission.
    pub fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.resolve_query_set(&self.queries, 0..2 * self.labels.len() as u32, &self.resolved, 0);
    }

    /// Each timed pass's duration, in recording order (waits for the GPU).
    pub fn durations(&self, ctx: &Context) -> Result<Vec<(&'static str, Duration)>> {
        let stamps: Vec<u64> = read(ctx, "timestamps", &self.resolved, 2 * self.labels.len())?;
        let period = ctx.queue.get_timestamp_period() as f64;
        Ok(self.labels.iter().zip(stamps.chunks_exact(2)).map(|(&l, s)| (l, Duration::from_nanos((s[1].saturating_sub(s[0]) as f64 * period) as u64))).collect())
    }
}
