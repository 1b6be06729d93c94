//! Free-surface detection variants (`numerics.free_surface.method`): in a settled tank,
//! each flags the top layers and no particle deep inside, along the wall included.

use imps::run::build_simulation;
use imps::scene::Scene;
use std::path::Path;

#[test]
fn every_detection_flags_the_top_and_nothing_deep_inside() {
    for method in ["number_density", "distribution"] {
        let o = vec![(
            "numerics.free_surface.method".to_string(),
            method.to_string(),
        )];
        let scene = Scene::load(Path::new("cases/hydrostatic_circle_tight.toml"), &o).unwrap();
        let (mut sim, _) = build_simulation::<2>(&scene).unwrap();
        for _ in 0..400 {
            if let Err(e) = sim.step() {
                panic!("{method}: {e}");
            }
        }
        let l = sim.settings().spacing;
        let p = sim.particles();
        let top = p.position.iter().map(|x| x[1]).fold(f64::MIN, f64::max);
        let flagged: Vec<f64> = (0..p.len())
            .filter(|&i| p.surface[i])
            .map(|i| p.position[i][1])
            .collect();
        let deep = flagged.iter().filter(|&&y| y < top - 3.0 * l).count();
        let near_top = flagged.iter().filter(|&&y| y > top - 1.5 * l).count();
        // The top row spans the circle's chord at y = 0, about 2 r / l = 30 particles; at
        // its ends the wall fills the neighbourhood, so not all of them are surface.
        let row = p.position.iter().filter(|x| x[1] > top - 0.5 * l).count();
        eprintln!(
            "{method}: {} flagged, {deep} deeper than 3 l, {near_top} in the top 1.5 l (top row {row})",
            flagged.len()
        );
        assert_eq!(deep, 0, "{method}: interior particles flagged as surface");
        assert!(
            near_top >= row / 2,
            "{method}: only {near_top} of the top row's {row} particles flagged"
        );
    }
}
