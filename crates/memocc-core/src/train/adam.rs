//! Adam (Kingma and Ba, 2015) over a [`Net`]'s parameters, in their flat order (or any
//! flat parameter vector: the key layer's).

use super::Net;

#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    pub learning_rate: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// Steps taken.
    pub t: u32,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl Adam {
    /// PyTorch's defaults but the learning rate.
    pub fn new(parameters: usize, learning_rate: f32) -> Adam {
        Adam { learning_rate, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: vec![0.0; parameters], v: vec![0.0; parameters] }
    }

    /// One update of `net` along `grad` (bias-corrected moments).
    pub fn step(&mut self, net: &mut Net<f32>, grad: &Net<f32>) {
        let mut p = net.flat();
        self.step_flat(&mut p, &grad.flat());
        net.set_flat(&p);
    }

    /// One update of the parameters `p` along `g`.
    pub fn step_flat(&mut self, p: &mut [f32], g: &[f32]) {
        assert_eq!((g.len(), p.len()), (self.m.len(), self.m.len()), "Adam made for this many parameters");
        self.t += 1;
        let (c1, c2) = (1.0 - self.beta1.powi(self.t as i32), 1.0 - self.beta2.powi(self.t as i32));
        for i in 0..p.len() {
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * g[i];
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * g[i] * g[i];
            p[i] -= self.learning_rate * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + self.eps);
        }
    }
}
