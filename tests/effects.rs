//! Effect parts chosen by the case file: the Courant limit `numerics.cfl` (each step takes
//! `min(dt, cfl l / max |v|)` with the previous step's largest speed) and the viscosity's
//! wall part (`physics.no_slip`).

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

/// The viscosity's wall part: a column sliding along the floor is braked at the floor with
/// no-slip walls and not with free-slip ones (`physics.no_slip`).
#[test]
fn no_slip_walls_brake_the_layer_next_to_them() {
    let floor_speed = |no_slip: &str| {
        let o = vec![
            ("effects".to_string(), "[\"viscosity\"]".to_string()),
            ("physics.viscosity".to_string(), "1e-3".to_string()),
            ("physics.no_slip".to_string(), no_slip.to_string()),
        ];
        let scene = Scene::load(Path::new("cases/dam_break_2d.toml"), &o).unwrap();
        let (mut sim, _) = build_simulation::<2>(&scene).unwrap();
        let l = sim.settings().spacing;
        for v in sim.particles_mut().velocity.iter_mut() {
            v[0] = 0.1;
        }
        for _ in 0..50 {
            sim.step().unwrap();
        }
        let p = sim.particles();
        let near: Vec<f64> = (0..p.len())
            .filter(|&i| p.position[i][1] < 2.0 * l && p.position[i][0] > 0.03)
            .map(|i| p.velocity[i][0])
            .collect();
        near.iter().sum::<f64>() / near.len() as f64
    };
    let (stick, slip) = (floor_speed("true"), floor_speed("false"));
    eprintln!("floor layer: no-slip {stick:.4} m/s, free-slip {slip:.4} m/s");
    assert!(slip > 0.095, "free slip braked the floor layer to {slip}");
    assert!(
        stick < slip - 0.01,
        "no-slip {stick} against free-slip {slip}"
    );
}
