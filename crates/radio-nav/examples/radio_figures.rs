//! The radio figures on seeds no test uses: per method the median and 95th-percentile error
//! against truth and in the model frame, the median σ, and the share of fixes inside their 95 %
//! ellipsoid. `cargo run --release -p radio-nav --example radio_figures -- [FIRST_SEED] [COUNT]`
#![allow(clippy::unwrap_used, clippy::print_stdout, missing_docs)]

#[path = "../tests/it/common.rs"]
mod common;

use common::*;
use radio_nav::solve::cylindrical;

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let first = args.first().copied().unwrap_or(1000);
    let count = args.get(1).copied().unwrap_or(40);
    let names = ["xband_doppler", "xband_doppler_range", "uhf_doppler"];
    let mut err = vec![Vec::new(); 3];
    let mut sig = vec![Vec::new(); 3];
    let mut cyl = Vec::new();
    let mut inside = [0; 3];
    for seed in first..first + count {
        let out = simulate(seed, 1, 2);
        let f = fixes(&data(&out));
        for (k, fix) in [&f.xband_doppler, &f.xband_doppler_range, &f.uhf_doppler].into_iter().enumerate() {
            err[k].push((fix.position_mbf_m - lander_mbf()).norm());
            sig[k].push(fix.sigma_m());
            if mahalanobis2(fix, &lander_mbf()) < 7.815 {
                inside[k] += 1;
            }
        }
        let tm = truth_in_model_frame(&out, f.xband_doppler.mid_tdb_s);
        let c = cylindrical(&lander_mbf()) * (f.xband_doppler.position_mbf_m - tm);
        cyl.push(c[0].abs().max(c[1].abs()));
    }
    println!("seeds {first}..{}", first + count);
    for k in 0..3 {
        println!(
            "{:<20} error median {:8.2} m  q95 {:8.2} m  sigma median {:8.2} m  inside 95%: {}/{}",
            names[k],
            pct(&mut err[k], 0.5),
            pct(&mut err[k], 0.95),
            pct(&mut sig[k], 0.5),
            inside[k],
            count
        );
    }
    println!(
        "xband_doppler, model frame, max(|spin-axis|, |east|) error: median {:.2} m, q95 {:.2} m",
        pct(&mut cyl, 0.5),
        pct(&mut cyl, 0.95)
    );
    let total: i32 = inside.iter().sum();
    println!(
        "all fixes inside their 95 % ellipsoid: {total}/{} = {:.3}",
        3 * count,
        f64::from(total) / (3 * count) as f64
    );
}
