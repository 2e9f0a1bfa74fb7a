//! Time of one batched forward pass of the shipped prior's architecture
//! (62 -> 4 x 128 -> 14, swish), against the plainest f32 loops over the row-major
//! kernel in the same run (same summation order, so the same bits: checked).
//!
//! `cargo run --release -p pgcem-worker --example mlp_speed -- --batch 48 --repeats 2001`
//! (48 rows: one rollout thread's share of N = 96 on 2 threads).

use clap::Parser;
use rand::SeedableRng;
use std::time::Instant;

use pgcem_worker::policy::mlp::{swish, Mlp, Workspace};

#[derive(Parser)]
struct Args {
    /// Rows per forward pass.
    #[arg(long, default_value_t = 48)]
    batch: usize,
    /// Timed calls of each; the median is reported.
    #[arg(long, default_value_t = 2001)]
    repeats: usize,
}

const SIZES: [usize; 6] = [62, 128, 128, 128, 128, 14];

/// Row by row, `z_j = b_j + sum_k W[k, j] x_k` in increasing k.
fn naive(mlp: &Mlp, x: &[f32], batch: usize, out: &mut Vec<f32>) {
    out.clear();
    let (mut a, mut z) = (Vec::with_capacity(128), Vec::with_capacity(128));
    for row in x.chunks_exact(mlp.in_dim()).take(batch) {
        a.clear();
        a.extend_from_slice(row);
        for l in 0..mlp.num_layers() {
            let (n_in, n_out) = mlp.layer_dims(l);
            let (w, b) = (mlp.kernel(l), mlp.bias(l));
            z.clear();
            z.extend((0..n_out).map(|j| (0..n_in).fold(b[j], |acc, k| acc + w[k * n_out + j] * a[k])));
            if l + 1 < mlp.num_layers() {
                z.iter_mut().for_each(|v| *v = swish(*v));
            }
            std::mem::swap(&mut a, &mut z);
        }
        out.extend_from_slice(&a);
    }
}

fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() {
    let args = Args::parse();
    let batch = args.batch.max(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mlp = Mlp::init(&SIZES, 1.0, &mut rng).expect("valid sizes");
    let x: Vec<f32> = (0..batch * SIZES[0]).map(|i| ((i * 7919 % 2003) as f32 / 1001.5) - 1.0).collect();
    let (mut ws, mut reference) = (Workspace::new(), Vec::new());
    naive(&mlp, &x, batch, &mut reference);
    assert_eq!(mlp.forward(&x, batch, &mut ws), &reference[..], "forward differs from the naive loops");
    // Interleaved, so that both see the same machine.
    let (mut fast, mut slow) = (Vec::new(), Vec::new());
    for _ in 0..args.repeats.max(1) {
        let t = Instant::now();
        std::hint::black_box(mlp.forward(std::hint::black_box(&x), batch, &mut ws));
        fast.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        naive(&mlp, std::hint::black_box(&x), batch, &mut reference);
        std::hint::black_box(&reference);
        slow.push(t.elapsed().as_secs_f64());
    }
    let (fast, slow) = (median(fast), median(slow));
    let macs = SIZES.windows(2).map(|w| w[0] * w[1]).sum::<usize>() * batch;
    println!(
        "forward of {batch} rows (62-128x4-14): {:.1} us ({:.1} GMAC/s); naive loops {:.1} us; ratio naive / forward {:.2}",
        fast * 1e6,
        macs as f64 / fast / 1e9,
        slow * 1e6,
        slow / fast
    );
}
