//! Pictures of a DTM GeoTIFF written by `mapping`: the gray-coded heights and the hillshade
//! (sun at azimuth 315°, elevation 45°) as 8-bit PNGs beside it.
//!
//! `cargo run --release -p mapping --example dtm_pictures -- DTM.tif [OUT_PREFIX]`
#![allow(clippy::print_stdout)]

use std::path::PathBuf;

use mapping::products::{gray_coded, hillshade};
use mapping::writers::{read_geotiff, write_png8};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let input = PathBuf::from(args.get(1).ok_or_else(|| anyhow::anyhow!("usage: dtm_pictures DTM.tif [OUT_PREFIX]"))?);
    let prefix = args.get(2).map_or_else(|| input.with_extension("").display().to_string(), String::clone);
    let r = read_geotiff(&input)?;
    let (w, h) = (r.grid.cols, r.grid.rows);
    write_png8(&PathBuf::from(format!("{prefix}_gray.png")), w, h, 1, &gray_coded(&r))?;
    write_png8(&PathBuf::from(format!("{prefix}_hillshade.png")), w, h, 1, &hillshade(&r, 315.0, 45.0))?;
    println!("{}: {w}×{h} cells of {} m in {}", input.display(), r.grid.cell_m, r.grid.frame);
    Ok(())
}
