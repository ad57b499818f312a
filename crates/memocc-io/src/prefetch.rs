//! Frames decode on worker threads into a bounded window ahead of the consumer, so the
//! GPU never waits on a JPEG or PNG; they come out in order.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use memocc_core::Frame;

use crate::{FrameSource, Result};

struct State {
    /// Next position of `order` a worker will take.
    next: usize,
    /// Positions handed to the consumer so far.
    consumed: usize,
    ready: BTreeMap<usize, Result<Frame>>,
    stop: bool,
}

struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

/// An in-order iterator of `(frame index, decoded frame)`.
pub struct Prefetch {
    shared: Arc<Shared>,
    order: Arc<Vec<usize>>,
    workers: Vec<JoinHandle<()>>,
}

impl Prefetch {
    /// Decode `order` (frame indices of `source`) on `workers` threads, at most `ahead`
    /// frames ahead of the consumer (memory stays bounded however long the sequence).
    pub fn new(source: Arc<dyn FrameSource>, order: Vec<usize>, workers: usize, ahead: usize) -> Prefetch {
        let shared = Arc::new(Shared {
            state: Mutex::new(State { next: 0, consumed: 0, ready: BTreeMap::new(), stop: false }),
            changed: Condvar::new(),
        });
        let order = Arc::new(order);
        let ahead = ahead.max(1);
        let workers = (0..workers.max(1))
            .map(|_| {
                let (shared, order, source) = (shared.clone(), order.clone(), source.clone());
                std::thread::spawn(move || loop {
                    let position = {
                        let mut s = shared.state.lock().unwrap();
                        while !s.stop && s.next < order.len() && s.next >= s.consumed + ahead {
                            s = shared.changed.wait(s).unwrap();
                        }
                        if s.stop || s.next >= order.len() {
                            return;
                        }
                        s.next += 1;
                        s.next - 1
                    };
                    // A panic in a decoder must not leave the consumer waiting forever.
                    let frame = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| source.load(order[position])))
                        .unwrap_or_else(|_| Err(crate::Error::invalid(source.frame_name(order[position]), "the decoder panicked on this frame")));
                    shared.state.lock().unwrap().ready.insert(position, frame);
                    shared.changed.notify_all();
                })
            })
            .collect();
        Prefetch { shared, order, workers }
    }
}

impl Iterator for Prefetch {
    type Item = (usize, Result<Frame>);

    fn next(&mut self) -> Option<Self::Item> {
        let mut s = self.shared.state.lock().unwrap();
        let position = s.consumed;
        if position >= self.order.len() {
            return None;
        }
        let frame = loop {
            if let Some(frame) = s.ready.remove(&position) {
                break frame;
            }
            s = self.shared.changed.wait(s).unwrap();
        };
        s.consumed += 1;
        drop(s);
        self.shared.changed.notify_all();
        Some((self.order[position], frame))
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        self.shared.state.lock().unwrap().stop = true;
        self.shared.changed.notify_all();
        for worker in self.workers.drain(..) {
            let _ = worker.join();
        }
    }
}
