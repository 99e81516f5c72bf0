//! The radio figures on seeds no test uses: per method the median and 95th-percentile error
//! against truth, the median σ (√trace), and the share of fixes inside their 95 % ellipsoid with
//! the band a true 95 % allows at 3σ (binomial). `combined` is every sol-1 pass in one solution.
//! `cargo run --release -p radio-nav --example radio_figures -- [FIRST_SEED] [COUNT]`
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
    let mut err = vec![Vec::new(); 4];
    let mut sig = vec![Vec::new(); 4];
    let mut cyl = Vec::new();
    let mut inside = [0usize; 4];
    let mut refused = [0usize; 4];
    for seed in first..first + count {
        let out = simulate(seed, 1, 2);
        for (k, fix) in try_fixes(&data(&out)).into_iter().enumerate() {
            let Ok(fix) = fix else {
                refused[k] += 1;
                continue;
            };
            err[k].push((fix.position_mbf_m - lander_mbf()).norm());
            sig[k].push(fix.sigma_m());
            if mahalanobis2(&fix, &lander_mbf()) < CHI2_3_95 {
                inside[k] += 1;
            }
            if k == 0 {
                let tm = truth_in_model_frame(&out, fix.mid_tdb_s);
                let c = cylindrical(&lander_mbf()) * (fix.position_mbf_m - tm);
                cyl.push(c[0].abs().max(c[1].abs()));
            }
        }
    }
    println!("seeds {first}..{}", first + count);
    for k in 0..4 {
        let n = err[k].len();
        let (lo, hi) = share_band(n);
        println!(
            "{:<20} error median {:8.2} m  q95 {:8.2} m  sigma median {:8.2} m  inside 95%: {}/{} = {:.3} (3σ band {lo:.3}..{hi:.3}){}",
            METHODS[k],
            pct(&mut err[k], 0.5),
            pct(&mut err[k], 0.95),
            pct(&mut sig[k], 0.5),
            inside[k],
            n,
            inside[k] as f64 / n as f64,
            if refused[k] > 0 { format!("  refused {}", refused[k]) } else { String::new() }
        );
    }
    println!(
        "xband_doppler, model frame, max(|spin-axis|, |east|) error: median {:.2} m, q95 {:.2} m",
        pct(&mut cyl, 0.5),
        pct(&mut cyl, 0.95)
    );
}
