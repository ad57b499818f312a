//! Hand-built weights in a known layout prove that the first layer's input channels are
//! `[x (C), v, h (C), rho]` and that the 3x3x3 kernel axes (kd, kh, kw) are the grid's
//! (x, y, z), as docs/ARCHITECTURE.md section 6 says, on the CPU and on the GPU.

mod support;

use memocc_core::cpu::{fuse::MemoryState, sigmoid};
use memocc_core::{FusionMode, GateWeights, MapperConfig, Weights};
use support::*;

const C: usize = ROOM_CLASSES as usize + 2;
const H: usize = 2;
const INPUTS: usize = 2 * C + 2;

fn mapper_config(write_gate: GateWeights) -> MapperConfig {
    let mut w = Weights::prior(C);
    w.hidden = H;
    w.read_gate = GateWeights { w1: vec![0.0; H * INPUTS], b1: vec![0.0; H], w2: vec![0.0; H * 27], b2: 0.0 };
    w.write_gate = write_gate;
    let mut config = MapperConfig::new(Room::grid(), ROOM_CLASSES, w);
    config.fusion = FusionMode::Smec;
    config
}

/// A state with memory and confidence at one voxel only, and a frame that sees the free
/// space around it (camera facing the -x wall across the room).
fn probe_voxel_and_frame() -> (usize, MemoryState, memocc_core::Frame) {
    let grid = Room::grid();
    let q = grid.voxel_of_point([-0.5, 0.1, 1.1]).unwrap();
    let qi = grid.voxel_index(q[0], q[1], q[2]);
    let n = grid.voxel_count();
    let mut state = MemoryState::empty(n, C, 0, true); // load_state derives the support
    for k in 0..C {
        state.memory[k * n + qi] = 0.05 * (k + 1) as f32;
    }
    state.confidence[qi] = 4.0; // rho = 0.5
    let frame = render(&Room::new(), look_at([1.5, 0.1, 1.1], [-1.8, 0.1, 1.1]), &RenderOptions::default(), &mut Rng(3));
    (qi, state, frame)
}

#[test]
fn first_layer_reads_x_v_h_rho_in_that_order() {
    // Every input channel gets its own weight, so any other order changes the sum.
    let w1: Vec<f32> = (0..H * INPUTS).map(|i| 0.01 * (i % INPUTS + 1) as f32 * if i < INPUTS { 1.0 } else { -0.5 }).collect();
    let b1 = [0.02, 3.0];
    let gate = GateWeights { w1: w1.clone(), b1: b1.to_vec(), w2: vec![0.0; H * 27], b2: 0.0 };
    let n = Room::grid().voxel_count();
    // The same memory everywhere, distinct per channel, and rho = 0.5.
    let mut state = MemoryState::empty(n, C, 0, true); // load_state derives the support
    for k in 0..C {
        state.memory[k * n..(k + 1) * n].fill(0.05 * (k + 1) as f32);
    }
    state.confidence.fill(4.0);
    // Looking at the table and the wall behind it: surface voxels of several classes.
    let opts = RenderOptions { label_noise: 0.3, ..Default::default() };
    let frame = render(&Room::new(), look_at([-1.0, 0.1, 1.4], [0.6, 0.0, 0.7]), &opts, &mut Rng(3));
    for mut mapper in both_mappers(&mapper_config(gate.clone())) {
        mapper.load_state(state.clone()).unwrap();
        mapper.integrate(&frame).unwrap();
        let inter = mapper.read_intermediates().unwrap().in_grid_order();
        let obs = inter.dense_obs(C); // x where lift wrote it, zero elsewhere
        let (mut surfaces, mut computed) = (0, 0);
        for voxel in 0..n {
            let x: Vec<f32> = (0..C).map(|k| obs[k * n + voxel]).collect();
            let mixed = x[1..].iter().filter(|&&e| e > 0.0).count() >= 2;
            surfaces += mixed as usize;
            let mut z = x; // x
            z.push(obs[C * n + voxel]); // v
            z.extend((0..C).map(|k| state.memory[k * n + voxel])); // h
            z.push(0.5); // rho = c / tau
            // Only the voxels of the frame's dilated bricks are computed (the 3x3x3 layer
            // of a seen voxel reads nothing else); the rest stay zero.
            let [ix, iy, iz] = Room::grid().voxel_coords(voxel);
            let dilated = inter.bricks.dilated.contains(&memocc_core::cpu::active_bricks::pack_brick([ix / 8, iy / 8, iz / 8]));
            computed += dilated as usize;
            for unit in 0..H {
                let full = (b1[unit] + (0..INPUTS).map(|j| w1[unit * INPUTS + j] * z[j]).sum::<f32>()).max(0.0);
                let want = if dilated { full } else { 0.0 };
                let got = inter.hidden[memocc_core::cpu::gates::hidden_at(n, H.div_ceil(4), 0, unit, voxel)];
                assert!((got - want).abs() < 1e-5, "{}: hidden unit {unit} at voxel {voxel} is {got}, the [x, v, h, rho] layout gives {want}", mapper.backend());
            }
        }
        assert!(surfaces >= 10, "{}: the frame must see voxels holding several classes, saw {surfaces}", mapper.backend());
        assert!(computed > 100, "{}: {computed} of {n} voxels in dilated bricks", mapper.backend());
    }
}

#[test]
fn kernel_axes_are_grid_x_y_z() {
    // Hidden units respond to rho alone, which is non-zero only at the probe voxel q: a
    // delta. Then alpha at q + d reads tap (1 - dx, 1 - dy, 1 - dz) of the kernel
    // (cross-correlation: out[p] = sum w[kd, kh, kw] in[p + (kd - 1, kh - 1, kw - 1)]).
    let mut w1 = vec![0.0; H * INPUTS];
    w1[INPUTS - 1] = 1.0; // unit 0 = relu(rho)
    w1[INPUTS + INPUTS - 1] = 2.0; // unit 1 = relu(2 rho)
    let w2: Vec<f32> = (0..H * 27).map(|i| 0.1 + 0.07 * (i % 27) as f32 - 0.05 * (i / 27) as f32).collect();
    let b2 = -0.4;
    let gate = GateWeights { w1, b1: vec![0.0; H], w2: w2.clone(), b2 };
    let (qi, state, frame) = probe_voxel_and_frame();
    let grid = Room::grid();
    let n = grid.voxel_count();
    let q = grid.voxel_coords(qi);
    for mut mapper in both_mappers(&mapper_config(gate)) {
        mapper.load_state(state.clone()).unwrap();
        mapper.integrate(&frame).unwrap();
        let inter = mapper.read_intermediates().unwrap().in_grid_order();
        let obs = inter.dense_obs(C); // x where lift wrote it, zero elsewhere
        let mut checked = 0;
        for i in 0..n {
            let v = obs[C * n + i];
            if v == 0.0 {
                continue;
            }
            let p = grid.voxel_coords(i);
            let d = [0, 1, 2].map(|a| q[a] as i32 - p[a] as i32);
            let pre = if d.iter().all(|x| x.abs() <= 1) {
                let tap = (((d[0] + 1) * 3 + (d[1] + 1)) * 3 + (d[2] + 1)) as usize;
                checked += 1;
                b2 + w2[tap] * 0.5 + w2[27 + tap] * 1.0
            } else {
                b2
            };
            let got = inter.gates[i];
            assert!((got - sigmoid(pre)).abs() < 1e-6, "{}: alpha at offset {:?} from the probe is {got}, the layout gives {}", mapper.backend(), d.map(|x| -x), sigmoid(pre));
        }
        assert!(checked >= 20, "{}: only {checked} of the 27 taps were visible", mapper.backend());
    }
}
