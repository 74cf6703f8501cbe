//! The classic "hold model" of event-set benchmarks: N pending events; repeatedly pop the
//! earliest and push one with an exponential increment. Compared: our `EventQueue` (binary heap,
//! sequence number, lazy cancellation; FIFO and shuffled ties), a bare `BinaryHeap` and the
//! `priority-queue` crate keyed by (time, seq). Also schedule+cancel pairs. Run:
//! `cargo bench --bench kernel`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use kairos::kernel::{EventQueue, TieOrder};
use kairos::time::SimTime;
use priority_queue::PriorityQueue;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::hint::black_box;

/// Pre-drawn exponential increments (mean 1 ms) so that RNG cost is not measured.
fn increments(n: usize) -> Vec<u64> {
    let mut r = ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| {
            let u: f64 = r.random::<f64>();
            (-(1.0 - u).ln() * 1e6) as u64
        })
        .collect()
}

const OPS: usize = 10_000;

fn hold(c: &mut Criterion) {
    let incs = increments(1 << 16);
    let mut g = c.benchmark_group("hold");
    g.throughput(Throughput::Elements(OPS as u64));
    for &n in &[100usize, 1_000, 10_000, 100_000] {
        g.bench_with_input(BenchmarkId::new("binary_heap", n), &n, |b, &n| {
            let mut q = EventQueue::new(TieOrder::Fifo);
            for i in 0..n {
                q.schedule(SimTime(incs[i % incs.len()]), i as u32);
            }
            let mut k = 0usize;
            b.iter(|| {
                for _ in 0..OPS {
                    let (t, p) = q.pop().unwrap();
                    k = (k + 1) & (incs.len() - 1);
                    q.schedule(SimTime(t.0 + incs[k]), black_box(p));
                }
            });
        });
        // The same with the kernel's `--shuffle-ties` order: the tie key is a hash of the
        // sequence number, which costs one mix per insertion.
        g.bench_with_input(BenchmarkId::new("binary_heap_shuffled", n), &n, |b, &n| {
            let mut q = EventQueue::new(TieOrder::Shuffled(7));
            for i in 0..n {
                q.schedule(SimTime(incs[i % incs.len()]), i as u32);
            }
            let mut k = 0usize;
            b.iter(|| {
                for _ in 0..OPS {
                    let (t, p) = q.pop().unwrap();
                    k = (k + 1) & (incs.len() - 1);
                    q.schedule(SimTime(t.0 + incs[k]), black_box(p));
                }
            });
        });
        // Baseline: a bare BinaryHeap of (time, seq) with no payload, handles or cancellation,
        // to show what the slab and lazy cancellation cost on top.
        g.bench_with_input(BenchmarkId::new("bare_std_heap", n), &n, |b, &n| {
            let mut q: std::collections::BinaryHeap<Reverse<(u64, u64)>> = Default::default();
            let mut seq = 0u64;
            for i in 0..n {
                q.push(Reverse((incs[i % incs.len()], seq)));
                seq += 1;
            }
            let mut k = 0usize;
            b.iter(|| {
                for _ in 0..OPS {
                    let Reverse((t, _)) = q.pop().unwrap();
                    k = (k + 1) & (incs.len() - 1);
                    q.push(Reverse((t + incs[k], seq)));
                    seq += 1;
                }
            });
        });
        g.bench_with_input(BenchmarkId::new("priority_queue", n), &n, |b, &n| {
            let mut q: PriorityQueue<u64, Reverse<(u64, u64)>> = PriorityQueue::new();
            let mut seq = 0u64;
            for i in 0..n {
                q.push(seq, Reverse((incs[i % incs.len()], seq)));
                seq += 1;
            }
            let mut k = 0usize;
            b.iter(|| {
                for _ in 0..OPS {
                    let (_, Reverse((t, _))) = q.pop().unwrap();
                    k = (k + 1) & (incs.len() - 1);
                    q.push(seq, Reverse((t + incs[k], seq)));
                    seq += 1;
                }
            });
        });
    }
    g.finish();
}

fn schedule_cancel(c: &mut Criterion) {
    let incs = increments(1 << 16);
    let mut g = c.benchmark_group("schedule_cancel");
    g.throughput(Throughput::Elements(OPS as u64));
    let n = 1_000usize;
    g.bench_function("binary_heap/1000", |b| {
        let mut q = EventQueue::new(TieOrder::Fifo);
        for (i, &t) in incs.iter().enumerate().take(n) {
            q.schedule(SimTime(t), i as u32);
        }
        let mut k = 0usize;
        b.iter(|| {
            for _ in 0..OPS {
                k = (k + 1) & (incs.len() - 1);
                let h = q.schedule(SimTime(incs[k]), 0);
                black_box(q.cancel(h));
            }
            // Stale entries are discarded lazily; pop+push once so they do not pile up.
            let (t, p) = q.pop().unwrap();
            q.schedule(t, p);
        });
    });
    g.bench_function("priority_queue/1000", |b| {
        let mut q: PriorityQueue<u64, Reverse<(u64, u64)>> = PriorityQueue::new();
        let mut seq = 0u64;
        for &t in incs.iter().take(n) {
            q.push(seq, Reverse((t, seq)));
            seq += 1;
        }
        let mut k = 0usize;
        b.iter(|| {
            for _ in 0..OPS {
                k = (k + 1) & (incs.len() - 1);
                q.push(seq, Reverse((incs[k], seq)));
                black_box(q.remove(&seq));
                seq += 1;
            }
        });
    });
    g.finish();
}

criterion_group!(benches, hold, schedule_cancel);
criterion_main!(benches);
