//! Adds the orbital DTM to a dataset the simulator wrote before it made one: the same product
//! `roverloc simulate` now writes for the scenario and seed (the DTM's errors have their own
//! seed, so nothing else of the dataset would differ), its manifest record and its datum's true
//! offset. A development tool for re-scoring long scenarios without rendering them again.
//!
//! `cargo run --release -p sim --example add_orbital_dtm -- SCENARIO SEED DATASET`
#![allow(clippy::print_stdout, clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::PathBuf;

use dataset::manifest::{Georeference, OrbitalDtm};
use dataset::truth::TruthSummary;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::scenario::{derive_seed, seeds};
use sim::world::World;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scenario = sim::Scenario::load(args.get(1).expect("SCENARIO"))?.with_seed(args.get(2).expect("SEED").parse()?);
    let root = PathBuf::from(args.get(3).expect("DATASET"));
    let dcfg = scenario.scene.orbital.dtm.expect("the scenario asks for no orbital DTM");
    let world = World::generate(&scenario.scene.world, derive_seed(scenario.seed, seeds::WORLD))?;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(scenario.seed, seeds::ORBITAL_DTM));
    let d = sim::orbital::orbital_dtm(
        &world,
        scenario.scene.orbital.extent_m,
        dcfg.post_m,
        dcfg.footprint_m,
        &scenario.noise.orbital.dtm,
        &mut rng,
    );
    let ds = dataset::Dataset::load(&root)?;
    let mut manifest = ds.manifest.clone();
    let ortho = manifest.orbital_images.iter().find(|o| o.id == "ortho").expect("an orbital image \"ortho\"").clone();
    let summary_file = manifest.truth.as_ref().and_then(|t| t.summary.clone()).expect("a truth summary");
    let mut summary: TruthSummary = ron::from_str(&std::fs::read_to_string(root.join(&summary_file))?)?;
    let tie = summary.orbital_georeference_error_en_m;
    let file = "orbital/dtm.exr".to_string();
    dataset::orbital_dtm::OrbitalDtmGrid::write(&root.join(&file), d.n, d.n, d.height_m.clone())?;
    manifest.orbital_dtms.retain(|o| o.id != "dtm");
    manifest.orbital_dtms.push(OrbitalDtm {
        id: "dtm".into(),
        file,
        width: d.n,
        height: d.n,
        georeference: Georeference {
            map_origin_ocentric_deg_deg_m: ortho.georeference.map_origin_ocentric_deg_deg_m,
            easting_of_first_pixel_m: d.true_east_first_m + tie[0],
            northing_of_first_pixel_m: d.true_north_first_m + tie[1],
            gsd_m: d.post_m,
            sigma_m: ortho.georeference.sigma_m,
        },
        orthoimage: Some("ortho".into()),
        vertical_sigma_m: d.stated_sigma_m,
        datum_sigma_m: scenario.noise.orbital.dtm.datum_sigma_m,
        errors: Some(d.stated_errors),
    });
    summary.orbital_dtm_datum_offset_m.insert("dtm".into(), d.datum_offset_m);
    let pretty = ron::ser::PrettyConfig::new();
    std::fs::write(root.join(&summary_file), ron::ser::to_string_pretty(&summary, pretty)?)?;
    std::fs::write(root.join(dataset::manifest::MANIFEST_FILE), dataset::write::manifest_to_ron(&manifest)?)?;
    dataset::Dataset::load(&root)?;
    println!(
        "{}: orbital DTM {}² posts, datum offset {:+.2} m, stated σ {:.2} m",
        root.display(),
        d.n,
        d.datum_offset_m,
        d.stated_sigma_m
    );
    Ok(())
}
