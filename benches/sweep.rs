//! Speed of sweeps, end to end (spec to Parquet file, every core). Target (issue "Sweeps", on
//! the 2-core CI machine): 10,000 run-B simulations < 60 s, so 1,000 < 6 s here (the whole
//! 10,000 is the documented command in docs/sweeps.md, "Speed": a criterion sample of it would
//! take ten minutes).

use criterion::{Criterion, criterion_group, criterion_main};
use scolio_studio::sweep::{Shard, file::parse_sweep, run};
use std::path::Path;

fn sweep_speed(c: &mut Criterion) {
    let text = std::fs::read_to_string("assets/sweeps/run_b_seeds.toml").unwrap();
    let s = parse_sweep(&text, Path::new("assets/sweeps/run_b_seeds.toml")).unwrap();
    assert_eq!(s.total_runs(), 1000);
    let out = std::env::temp_dir().join("scolio-bench-sweep.parquet");
    let mut group = c.benchmark_group("sweep");
    group.sample_size(10);
    // Target < 6 s.
    group.bench_function("run B, MRAIC, 1000 seeds to Parquet", |b| {
        b.iter(|| run(&s, &out, Shard::ALL, 0, &mut |_, _| {}).unwrap())
    });
    group.finish();
}

criterion_group!(benches, sweep_speed);
criterion_main!(benches);
