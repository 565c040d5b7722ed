//! Cold steps for the step benchmark (`benches/step.rs`, group `step_iiwa14_cold`) and
//! `examples/step_cold.rs`: the step as the service pays for it. Between two messages the
//! service's transport (sockets, HTTP/2, protobuf, the async runtime) runs through megabytes
//! of data and thousands of branches of its own, so each step starts with cold caches and
//! branch predictors, which steps run back to back never do.

// Each of the two users takes what it needs.
#![allow(dead_code)]

use std::hint::black_box;

/// What the service's transport leaves behind between two messages: the caches filled with
/// its own data and the branch predictors trained on its own branches.
pub struct Disturbance {
    /// Swept with one write per 64-byte line.
    sweep: Vec<u8>,
    pass: u8,
    /// Seeded random words whose low bits pick a branch.
    outcomes: Vec<u64>,
}

impl Disturbance {
    pub fn new() -> Self {
        let mut state: u64 = 0x00C0_1D5E_ED00;
        let outcomes = (0..1 << 16)
            .map(|_| {
                // xorshift64
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            })
            .collect();
        Disturbance {
            sweep: vec![0; 8 << 20],
            pass: 0,
            outcomes,
        }
    }

    /// Evicts the caches and scrambles the branch predictors.
    pub fn run(&mut self) {
        self.pass = self.pass.wrapping_add(1);
        for line in self.sweep.chunks_mut(64) {
            line[0] = self.pass;
        }
        black_box(&self.sweep);
        let mut acc = 0u64;
        for (i, &word) in self.outcomes.iter().enumerate() {
            if word & 1 == 0 {
                acc = acc.wrapping_add(i as u64);
            } else if word & 2 == 0 {
                acc ^= word;
            } else {
                acc = acc.rotate_left(3);
            }
        }
        black_box(acc);
    }
}
