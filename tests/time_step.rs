//! The Courant limit `numerics.cfl`: each step takes `min(dt, cfl l / max |v|)` with the
//! previous step's largest speed, so a collapsing column gets shorter steps as it speeds up.

use imps::run::build_simulation;
use imps::scene::Scene;
use std::path::Path;

#[test]
fn cfl_limit_shortens_steps_as_the_flow_speeds_up() {
    let o = vec![
        ("numerics.cfl".to_string(), "0.1".to_string()),
        ("numerics.dt".to_string(), "0.001".to_string()),
    ];
    let scene = Scene::load(Path::new("cases/dam_break_2d.toml"), &o).unwrap();
    let (mut sim, _) = build_simulation::<2>(&scene).unwrap();
    let l = sim.settings().spacing;
    let (mut prev_speed, mut shortened, mut t) = (0.0f64, 0, 0.0);
    for _ in 0..150 {
        let st = sim.step().unwrap();
        assert!(st.dt <= 0.001, "step {} took dt = {}", st.step, st.dt);
        if prev_speed > 0.0 {
            let limit = 0.1 * l / prev_speed;
            assert!(
                st.dt <= limit * (1.0 + 1e-12),
                "dt {} above the limit {limit}",
                st.dt
            );
        }
        if st.dt < 0.001 {
            shortened += 1;
        }
        t += st.dt;
        prev_speed = st.max_speed;
    }
    assert!(
        (sim.time() - t).abs() < 1e-12,
        "time {} is not the sum of the steps {t}",
        sim.time()
    );
    assert!(
        shortened > 50,
        "only {shortened} of 150 steps were shortened"
    );
}
