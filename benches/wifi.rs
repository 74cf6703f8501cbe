//! 802.11b channel: N = 10 and N = 50 saturated stations, 1000-byte payloads, 20 s simulated.
//!
//! Run: `cargo bench --bench wifi`. Besides criterion's wall time per run, prints events per
//! delivered packet, wall time per delivered packet and delivered packets per wall second.

use criterion::{Criterion, criterion_group, criterion_main};
use kairos::net::wifi::log::Outcome;
use kairos::net::wifi::{WifiConfig, run_network_only};
use kairos::rng::StreamFactory;
use kairos::time::SimDuration;
use std::hint::black_box;
use std::time::Instant;

fn saturated(n: usize, bytes: u32) -> WifiConfig {
    let mut t = String::from("nodes = [{ name = \"ap\" }");
    for i in 0..n {
        t += &format!(", {{ name = \"sta{i}\" }}");
    }
    t += "]\n";
    for i in 0..n {
        t += &format!(
            "[[traffic]]\nname = \"sat{i}\"\nkind = \"saturated\"\nsrc = \"sta{i}\"\ndst = \"ap\"\nbytes = {bytes}\n"
        );
    }
    WifiConfig::from_toml_str(&t).expect("bench config")
}

/// One instrumented run of `n` saturated stations for the per-packet figures (printed).
fn instrumented(n: usize, cfg: &WifiConfig, streams: &StreamFactory, dur: SimDuration) {
    let t0 = Instant::now();
    let net = run_network_only(cfg, streams, dur).expect("runs");
    let wall = t0.elapsed();
    let delivered = net
        .packets()
        .iter()
        .filter(|p| p.outcome == Some(Outcome::Delivered))
        .count() as f64;
    eprintln!(
        "wifi N={n} 1000 B 20 s: {delivered} delivered, {:.1} events/packet ({:.1} agenda pops), {:.2} us wall/packet, \
         {:.0} packets per wall second",
        net.events_processed() as f64 / delivered,
        net.agenda_pops() as f64 / delivered,
        wall.as_secs_f64() * 1e6 / delivered,
        delivered / wall.as_secs_f64()
    );
}

fn bench(c: &mut Criterion) {
    let dur = SimDuration::from_secs(20);
    let streams = StreamFactory::new(1, 0);
    let mut g = c.benchmark_group("wifi");
    g.sample_size(10);
    for n in [10, 50] {
        let cfg = saturated(n, 1000);
        instrumented(n, &cfg, &streams, dur);
        g.bench_function(format!("saturated_n{n}_1000B_20s"), |b| {
            b.iter(|| {
                black_box(
                    run_network_only(&cfg, &streams, dur)
                        .expect("runs")
                        .events_processed(),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
