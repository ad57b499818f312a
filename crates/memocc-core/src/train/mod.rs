//! Training the gates and the head (DESIGN.md section 8b): the fusion step unrolled over a
//! sequence of frames on a dense grid, its gradient by reverse mode written by hand
//! ([`unroll`]), and [`Adam`]. The arithmetic is generic over [`Real`]: in f32 it is the
//! CPU twins' (and so the shaders'), in f64 the gradient check's.
//!
//! Why by hand rather than an autodiff crate: the model is two small convolutions and an
//! elementwise recurrence, so the backward pass is a page; written over the twins'
//! arithmetic it keeps their sparsity (zero inputs skipped, only the voxels a frame sees
//! fused) and their order of operations, and it adds no dependency that would have to
//! match the twins' numbers.

mod adam;
mod checkpoint;
mod epoch;
pub mod keys;
mod net;
mod real;
mod record;
pub mod unroll;

pub use adam::Adam;
pub use checkpoint::Checkpoint;
pub use epoch::{epoch_order, epoch_record, train_epoch, validate};
pub use record::{record_steps, warm_start};
pub use net::{GateParams, HeadParams, Net};
pub use real::Real;
pub use unroll::{backward, decode_labels, forward, Sequence, Setup, Step, Unrolled, Variant, IGNORE};

#[cfg(test)]
mod tests;
