//! The trainable parameters (both gates and the optional head) in the layout of
//! [`Weights`], in any [`Real`]; gradients have the same shape.

use super::Real;
use crate::weights::{GateWeights, Head};
use crate::Weights;

#[derive(Clone, Debug, PartialEq)]
pub struct GateParams<R> {
    /// `[H][2C+2]`, as `GateWeights::w1`.
    pub w1: Vec<R>,
    pub b1: Vec<R>,
    /// `[H][27]`, as `GateWeights::w2`.
    pub w2: Vec<R>,
    pub b2: R,
}

#[derive(Clone, Debug, PartialEq)]
pub struct HeadParams<R> {
    /// `[K+1][C]`, as `Head::w`.
    pub w: Vec<R>,
    pub b: Vec<R>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Net<R> {
    pub channels: usize,
    pub hidden: usize,
    /// Write gate, read gate.
    pub gates: [GateParams<R>; 2],
    pub head: Option<HeadParams<R>>,
}

impl<R: Real> Net<R> {
    pub fn from_weights(w: &Weights) -> Net<R> {
        let v = |x: &[f32]| x.iter().map(|&a| R::of(a)).collect::<Vec<R>>();
        let gate = |g: &GateWeights| GateParams { w1: v(&g.w1), b1: v(&g.b1), w2: v(&g.w2), b2: R::of(g.b2) };
        Net {
            channels: w.channels,
            hidden: w.hidden,
            gates: [gate(&w.write_gate), gate(&w.read_gate)],
            head: w.head.as_ref().map(|h| HeadParams { w: v(&h.w), b: v(&h.b) }),
        }
    }

    /// The same shape, every parameter zero (a gradient accumulator).
    pub fn zeros_like(&self) -> Net<R> {
        let mut z = self.clone();
        z.for_each_slice(|s| s.fill(R::ZERO));
        z
    }

    /// Every parameter slice in a fixed order (the order `Adam` keeps its moments in).
    pub fn for_each_slice(&mut self, mut f: impl FnMut(&mut [R])) {
        for g in &mut self.gates {
            f(&mut g.w1);
            f(&mut g.b1);
            f(&mut g.w2);
            f(std::slice::from_mut(&mut g.b2));
        }
        if let Some(h) = &mut self.head {
            f(&mut h.w);
            f(&mut h.b);
        }
    }

    /// The parameters as one vector, in `for_each_slice` order.
    pub fn flat(&self) -> Vec<R> {
        let mut out = Vec::new();
        self.clone().for_each_slice(|s| out.extend_from_slice(s));
        out
    }

    /// Overwrite the parameters from `flat` (as [`Net::flat`] gives them).
    pub fn set_flat(&mut self, flat: &[R]) {
        let mut at = 0;
        self.for_each_slice(|s| {
            s.copy_from_slice(&flat[at..at + s.len()]);
            at += s.len();
        });
        assert_eq!(at, flat.len(), "a flat vector of this net's size");
    }

    /// `self += other` (same shape).
    pub fn add(&mut self, other: &Net<R>) {
        let other = other.flat();
        let mut at = 0;
        self.for_each_slice(|s| {
            for x in s.iter_mut() {
                *x += other[at];
                at += 1;
            }
        });
    }
}

impl Net<f32> {
    /// Weights with these parameters and `base`'s metadata.
    pub fn to_weights(&self, base: &Weights) -> Weights {
        let gate = |g: &GateParams<f32>| GateWeights { w1: g.w1.clone(), b1: g.b1.clone(), w2: g.w2.clone(), b2: g.b2 };
        Weights {
            channels: self.channels,
            hidden: self.hidden,
            write_gate: gate(&self.gates[0]),
            read_gate: gate(&self.gates[1]),
            head: self.head.as_ref().map(|h| Head { w: h.w.clone(), b: h.b.clone() }),
            key: base.key.clone(),
            meta: base.meta.clone(),
        }
    }
}
