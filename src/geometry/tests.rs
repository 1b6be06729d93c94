//! Tests across the module: CSG, transforms, walls and case-file specs.

use super::*;
use nalgebra::vector;

/// Deterministic points in `[-lo, lo]^D`.
fn points<const D: usize>(n: usize, lo: f64) -> Vec<Vector<D>> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| Vector::<D>::from_fn(|_, _| lo * (2.0 * next() - 1.0)))
        .collect()
}

/// Central-difference check of the gradient, skipping points near a kink (where the
/// two one-sided differences disagree).
fn check_gradient<const D: usize>(field: &impl ImplicitField<D>, x: &Vector<D>) {
    let h = 1e-6;
    let (_, g) = field.eval(x);
    for k in 0..D {
        let mut e = Vector::<D>::zeros();
        e[k] = h;
        let f0 = field.value(x);
        let fwd = (field.value(&(x + e)) - f0) / h;
        let bwd = (f0 - field.value(&(x - e))) / h;
        if (fwd - bwd).abs() > 1e-4 {
            continue; // kink
        }
        let cd = (fwd + bwd) / 2.0;
        assert!(
            (cd - g[k]).abs() < 1e-5,
            "at {x:?}, d/dx{k}: analytic {} vs fd {cd}",
            g[k]
        );
    }
}

fn wall<const D: usize>(toml_shape: &str, params: &str) -> Wall<D> {
    let shape: ShapeSpec = toml::from_str(toml_shape).unwrap();
    let params: Params = toml::from_str(params).unwrap();
    build_wall(&shape, params).unwrap()
}

fn build_err<const D: usize>(toml_shape: &str, params: &str) -> String {
    let shape: ShapeSpec = toml::from_str(toml_shape).unwrap();
    let params: Params = toml::from_str(params).unwrap();
    build_wall::<D>(&shape, params).unwrap_err().to_string()
}

const CSG_2D: &str = r#"
type = "difference"
[a]
type = "smooth_union"
k = "k"
[[a.children]]
type = "rotate"
angle = "theta"
center = [0.2, 0.1]
shape = { type = "box", center = [0.0, 0.0], half_extents = [1.0, 0.5] }
[[a.children]]
type = "translate"
offset = ["dx", 0.3]
shape = { type = "circle", center = [0.0, 0.0], radius = "radius" }
[b]
type = "union"
children = [
  { type = "capsule", a = [-0.5, -0.5], b = [0.5, 0.2], radius = 0.1 },
  { type = "not", shape = { type = "half_space", point = [0.0, -1.2], normal = [0.1, 1.0] } },
  { type = "expr", f = "radius^2 - (x - 0.3)^2 - 2*y^2" },
]
"#;

const CSG_3D: &str = r#"
type = "intersection"
[[children]]
type = "rotate"
angle = "theta"
axis = [1.0, 1.0, 0.5]
center = [0.1, 0.0, 0.0]
shape = { type = "cylinder", center = [0.0, 0.0, 0.0], axis = [0.0, 0.0, 1.0], radius = "radius", half_length = 0.8 }
[[children]]
type = "smooth_intersection"
k = 0.2
children = [
  { type = "sphere", center = [0.0, 0.0, 0.0], radius = 1.5 },
  { type = "expr", f = "1 - x^2/4 - y^2 - abs(z)" },
]
[[children]]
type = "difference"
a = { type = "box", center = [0.0, 0.0, 0.0], half_extents = [1.0, 1.0, 1.0] }
b = { type = "capsule", a = [0.0, 0.0, -2.0], b = [0.0, 0.0, "dx"], radius = 0.2 }
"#;

const PARAMS: &str = "radius = 0.6\ntheta = 0.7\ndx = 0.4\nk = 0.3\n";

/// `compiled.rs`: the wall's compiled field gives the bits of the shape tree's walk, for
/// every kind of node, before and after a parameter change (a stale compiled field, one
/// not rebuilt by `set_param`, fails the second half).
#[test]
fn the_compiled_shape_gives_the_walks_bits() {
    fn same_bits<const D: usize>(w: &Wall<D>) {
        for x in points::<D>(2000, 2.0) {
            let (f, g) = w.eval(&x);
            let (fs, gs) = w.shape().eval(&x, w.params().values());
            assert_eq!(f.to_bits(), fs.to_bits(), "f at {x:?}");
            for k in 0..D {
                assert_eq!(g[k].to_bits(), gs[k].to_bits(), "grad f at {x:?}");
            }
        }
    }
    fn check<const D: usize>(shape: &str) {
        let mut w = wall::<D>(shape, PARAMS);
        same_bits(&w);
        let before = w.value(&Vector::<D>::repeat(0.3));
        for (name, v) in [("radius", 0.45), ("theta", -0.2), ("dx", 0.1), ("k", 0.05)] {
            w.set_param(name, v).unwrap();
        }
        assert_ne!(w.value(&Vector::<D>::repeat(0.3)), before);
        same_bits(&w);
    }
    check::<2>(CSG_2D);
    check::<3>(CSG_3D);
    // A 2D cylinder (a slab and a rectangle), a smooth union, and an expression whose
    // tape has a kink (the `exmex` fallback) and folded parameter terms.
    check::<2>(
        r#"
type = "smooth_union"
k = "k"
children = [
  { type = "cylinder", center = [0.1, 0.0], axis = [1.0, "dx"], radius = "radius" },
  { type = "cylinder", center = [0.0, 0.2], axis = [0.3, 1.0], radius = 0.2, half_length = "dx" },
  { type = "expr", f = "sqrt(x^2 + y^2) - radius * (1 + theta^2) + abs(x - dx)" },
]
"#,
    );
}

#[test]
fn csg_and_transform_gradients_2d() {
    let w = wall::<2>(CSG_2D, PARAMS);
    for x in points::<2>(400, 2.0) {
        check_gradient(&w, &x);
    }
}

#[test]
fn csg_and_transform_gradients_3d() {
    let w = wall::<3>(CSG_3D, PARAMS);
    for x in points::<3>(400, 2.0) {
        check_gradient(&w, &x);
    }
}

#[test]
fn rotation_and_translation_values() {
    // A box rotated by 90 degrees about (1, 0) swaps its extents about that center.
    let w = wall::<2>(
        r#"
type = "rotate"
angle = 1.5707963267948966
center = [1.0, 0.0]
shape = { type = "box", center = [1.0, 0.0], half_extents = [2.0, 0.5] }
"#,
        "",
    );
    assert!((w.value(&vector![1.0, 1.5]) - 0.5).abs() < 1e-12);
    assert!((w.value(&vector![2.0, 0.0]) - (-0.5)).abs() < 1e-12);
    let (_, g) = w.eval(&vector![1.0, 1.9]);
    assert!((g - vector![0.0, -1.0]).norm() < 1e-12);
    // 3D: rotating (1, 0, 0) by 90 degrees about z gives (0, 1, 0).
    let w = wall::<3>(
        r#"
type = "rotate"
angle = 1.5707963267948966
axis = [0.0, 0.0, 3.0]
shape = { type = "translate", offset = [1.0, 0.0, 0.0], shape = { type = "sphere", center = [0.0, 0.0, 0.0], radius = 0.5 } }
"#,
        "",
    );
    assert!((w.value(&vector![0.0, 1.0, 0.0]) - 0.5).abs() < 1e-12);
    assert!((w.value(&vector![1.0, 0.0, 0.0]) - (0.5 - 2f64.sqrt())).abs() < 1e-12);
}

/// Exact SDF: `|grad f| = 1` and stepping `f` along `-grad f` (towards the surface) lands
/// on the surface; no surface point is nearer than `|f|` (checked against samples).
#[test]
fn primitives_are_exact_distances() {
    let shapes_2d = [
        r#"{ type = "circle", center = [0.1, -0.2], radius = 0.7 }"#,
        r#"{ type = "box", center = [0.1, -0.2], half_extents = [0.9, 0.4] }"#,
        r#"{ type = "capsule", a = [-0.5, 0.0], b = [0.5, 0.3], radius = 0.3 }"#,
        r#"{ type = "cylinder", center = [0.0, 0.0], axis = [1.0, 1.0], radius = 0.3, half_length = 0.6 }"#,
        r#"{ type = "half_space", point = [0.0, 0.3], normal = [1.0, 2.0] }"#,
        r#"{ type = "rotate", angle = 0.4, shape = { type = "box", center = [0.3, 0.0], half_extents = [0.5, 0.2] } }"#,
    ];
    for s in shapes_2d {
        #[derive(serde::Deserialize)]
        struct One {
            s: ShapeSpec,
        }
        let one: One = toml::from_str(&format!("s = {s}")).unwrap();
        let w: Wall<2> = build_wall(&one.s, Params::new()).unwrap();
        // Dense samples of the surface by projection from a ring of points.
        let surface: Vec<Vector<2>> = (0..2000)
            .map(|i| {
                let t = i as f64 / 2000.0 * std::f64::consts::TAU;
                vector![3.0 * t.cos(), 3.0 * t.sin()]
            })
            .chain(points::<2>(2000, 1.0))
            .filter_map(|x| w.project(&x, 1e-12, 50))
            .collect();
        for x in points::<2>(200, 1.5) {
            let (f, g) = w.eval(&x);
            assert!((g.norm() - 1.0).abs() < 1e-12, "{s}");
            let foot = x - g * f;
            assert!(
                w.value(&foot).abs() < 1e-9,
                "{s} at {x:?}: f(foot) = {}",
                w.value(&foot)
            );
            let nearest = surface
                .iter()
                .map(|p| (p - x).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                nearest >= f.abs() - 1e-9,
                "{s} at {x:?}: {nearest} < {}",
                f.abs()
            );
        }
    }
    let shapes_3d = [
        r#"type = "sphere"
center = [0.1, -0.2, 0.3]
radius = 0.7"#,
        r#"type = "box"
center = [0.1, -0.2, 0.0]
half_extents = [0.9, 0.4, 0.6]"#,
        r#"type = "cylinder"
center = [0.0, 0.0, 0.0]
axis = [1.0, 1.0, 1.0]
radius = 0.3
half_length = 0.6"#,
        r#"type = "capsule"
a = [0.0, 0.0, -0.5]
b = [0.2, 0.1, 0.5]
radius = 0.25"#,
    ];
    for s in shapes_3d {
        let w = wall::<3>(s, "");
        for x in points::<3>(300, 1.5) {
            let (f, g) = w.eval(&x);
            assert!((g.norm() - 1.0).abs() < 1e-12, "{s}");
            let foot = x - g * f;
            assert!(w.value(&foot).abs() < 1e-9, "{s} at {x:?}");
            let (d, n) = w.distance_normal(&x);
            assert!((d - f.abs()).abs() < 1e-12 && (n - g).norm() < 1e-12);
        }
    }
}

#[test]
fn parameter_change_changes_field_and_revision() {
    let mut w = wall::<2>(
        r#"
type = "sphere"
center = [0.0, "cy"]
radius = "radius"
"#,
        "radius = { value = 0.4, min = 0.05, max = 1.0 }\ncy = 0.0",
    );
    let x = vector![0.0, 0.1];
    assert!((w.value(&x) - 0.3).abs() < 1e-12);
    assert_eq!(w.revision(), 0);
    w.set_param("radius", 0.9).unwrap();
    assert!((w.value(&x) - 0.8).abs() < 1e-12);
    assert_eq!(w.revision(), 1);
    w.set_param("cy", 0.1).unwrap();
    assert!((w.value(&x) - 0.9).abs() < 1e-12);
    assert_eq!(w.revision(), 2);
    assert_eq!(w.params().get("radius"), Some(0.9));
    // rejected changes leave everything as it was
    let e = w.set_param("radius", 1.5).unwrap_err().to_string();
    assert!(e.contains("`radius`") && e.contains("[0.05, 1]"), "{e}");
    assert!(w
        .set_param("radus", 0.5)
        .unwrap_err()
        .to_string()
        .contains("`radus`"));
    assert_eq!(w.revision(), 2);
    assert!((w.value(&x) - 0.9).abs() < 1e-12);
    // expression walls read parameters at evaluation time too
    let mut w = wall::<3>(
        r#"type = "expr"
f = "r^2 - x^2 - y^2 - z^2""#,
        "r = 1.0",
    );
    assert!((w.value(&vector![0.5, 0.0, 0.0]) - 0.75).abs() < 1e-12);
    w.set_param("r", 2.0).unwrap();
    assert!((w.value(&vector![0.5, 0.0, 0.0]) - 3.75).abs() < 1e-12);
}

#[test]
fn bounds() {
    let b = wall::<2>(
        r#"type = "circle"
center = [1.0, 0.0]
radius = 0.5"#,
        "",
    )
    .bounds()
    .unwrap();
    assert_eq!(b, Aabb::new(vector![0.5, -0.5], vector![1.5, 0.5]));
    // intersection of an unbounded and a bounded node is bounded
    let b = wall::<2>(
        r#"type = "intersection"
children = [
  { type = "half_space", point = [0.0, 0.0], normal = [0.0, 1.0] },
  { type = "box", center = [0.0, 0.0], half_extents = [2.0, 1.0] },
]"#,
        "",
    )
    .bounds()
    .unwrap();
    assert_eq!(b, Aabb::new(vector![-2.0, -1.0], vector![2.0, 1.0]));
    // unions, translations and rotations of bounded nodes are bounded
    let w = wall::<2>(CSG_2D, PARAMS);
    let b = w.bounds().unwrap();
    for x in points::<2>(2000, 3.0) {
        if w.value(&x) > 0.0 {
            assert!(b.contains(&x), "{x:?} outside {b:?}");
        }
    }
    let w = wall::<3>(CSG_3D, PARAMS);
    let b = w.bounds().unwrap();
    for x in points::<3>(2000, 3.0) {
        if w.value(&x) > 0.0 {
            assert!(b.contains(&x), "{x:?} outside {b:?}");
        }
    }
    // unbounded: complement, half-space, infinite cylinder, expression, union with those
    for s in [
        r#"type = "not"
shape = { type = "circle", center = [0.0, 0.0], radius = 1.0 }"#,
        r#"type = "half_space"
point = [0.0, 0.0]
normal = [0.0, 1.0]"#,
        r#"type = "cylinder"
center = [0.0, 0.0]
axis = [0.0, 1.0]
radius = 1.0"#,
        r#"type = "expr"
f = "1 - x^2 - y^2""#,
        r#"type = "union"
children = [
  { type = "circle", center = [0.0, 0.0], radius = 1.0 },
  { type = "half_space", point = [0.0, 0.0], normal = [0.0, 1.0] },
]"#,
    ] {
        assert_eq!(wall::<2>(s, "").bounds(), None, "{s}");
    }
}

#[test]
fn wall_is_clone_send_sync() {
    fn check<T: Clone + Send + Sync + 'static>() {}
    check::<Wall<2>>();
    check::<Wall<3>>();
}

const EXAMPLE: &str = r#"
[wall.params]
radius = { value = 0.4, min = 0.05, max = 1.0 }
[wall.shape]
type = "sphere"          # alias "circle"
center = [0.0, 0.0]
radius = "radius"        # a string is a parameter reference, a number a constant
"#;

#[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TestWallSpec {
    params: Params,
    shape: ShapeSpec,
}

#[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct TestCase {
    wall: TestWallSpec,
}

#[test]
fn toml_round_trip() {
    let case: TestCase = toml::from_str(EXAMPLE).unwrap();
    assert_eq!(
        case.wall.shape,
        ShapeSpec::Sphere {
            center: vec![0.0.into(), 0.0.into()],
            radius: "radius".into()
        }
    );
    assert_eq!(
        case.wall.params.range("radius"),
        Some((Some(0.05), Some(1.0)))
    );
    let text = toml::to_string(&case).unwrap();
    let again: TestCase = toml::from_str(&text).unwrap();
    assert_eq!(case, again, "{text}");
    let w: Wall<2> = build_wall(&case.wall.shape, case.wall.params).unwrap();
    assert!((w.value(&vector![0.1, 0.0]) - 0.3).abs() < 1e-12);

    // The bigger trees survive a round trip as well, and "circle" reads as a sphere.
    for s in [CSG_2D, CSG_3D] {
        let spec: ShapeSpec = toml::from_str(s).unwrap();
        let text = toml::to_string(&spec).unwrap();
        assert_eq!(spec, toml::from_str::<ShapeSpec>(&text).unwrap(), "{text}");
    }
    let spec: ShapeSpec = toml::from_str("type = \"circle\"\ncenter = [1, 2]\nradius = 3").unwrap();
    assert_eq!(
        spec,
        ShapeSpec::Sphere {
            center: vec![1.0.into(), 2.0.into()],
            radius: 3.0.into()
        }
    );
}

#[test]
fn toml_unknown_keys_are_named() {
    let e = toml::from_str::<TestCase>(
        "[wall.params]\nr = 1.0\n[wall.shape]\ntype = \"sphere\"\ncenter = [0.0, 0.0]\nradius = \"r\"\nradiuss = 2\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("radiuss"), "{e}");
    // nested
    let e = toml::from_str::<ShapeSpec>(
        "type = \"union\"\nchildren = [{ type = \"box\", center = [0, 0], half_extent = [1, 1] }]\n",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("half_extent"), "{e}");
    let e = toml::from_str::<ShapeSpec>("type = \"sphere\"\ncenter = [0, 0]\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("radius"), "{e}");
    let e = toml::from_str::<ShapeSpec>("type = \"torus\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("torus"), "{e}");
}

#[test]
fn build_errors_name_the_field() {
    let params = "radius = 0.5";
    let e = build_err::<2>(
        r#"type = "union"
children = [
  { type = "circle", center = [0.0, 0.0], radius = "radius" },
  { type = "circle", center = [1.0, 0.0], radius = "radus" },
]"#,
        params,
    );
    assert_eq!(
        e,
        "wall.shape.children[1].radius: unknown parameter `radus` (known: `radius`)"
    );
    let e = build_err::<3>(
        r#"type = "sphere"
center = [0.0, 0.0]
radius = 1.0"#,
        params,
    );
    assert!(
        e.starts_with("wall.shape.center: expected a vector of 3 components, found 2"),
        "{e}"
    );
    let e = build_err::<2>(
        r#"type = "translate"
offset = [0.0, "dy"]
shape = { type = "expr", f = "1 - x^2" }"#,
        params,
    );
    assert!(
        e.starts_with("wall.shape.offset[1]: unknown parameter `dy`"),
        "{e}"
    );
    let e = build_err::<2>(
        r#"type = "difference"
a = { type = "box", center = [0.0, 0.0], half_extents = [1.0, 1.0] }
b = { type = "expr", f = "radius - x^2 - yy^2" }"#,
        params,
    );
    assert!(
        e.starts_with("wall.shape.b.f: unknown variable `yy`"),
        "{e}"
    );
    let e = build_err::<2>(
        r#"type = "expr"
f = "radius - (x^2""#,
        params,
    );
    assert!(
        e.starts_with("wall.shape.f: cannot parse expression"),
        "{e}"
    );
    let e = build_err::<2>(
        r#"type = "expr"
f = "radius - z""#,
        params,
    );
    assert!(e.contains("`z`"), "{e}");
    let e = build_err::<3>(
        r#"type = "rotate"
angle = 0.1
shape = { type = "circle", center = [0.0, 0.0, 0.0], radius = 1.0 }"#,
        params,
    );
    assert!(e.starts_with("wall.shape.axis:"), "{e}");
    let e = build_err::<2>(
        r#"type = "circle"
center = [0.0, 0.0]
radius = -1.0"#,
        params,
    );
    assert!(
        e.starts_with("wall.shape.radius: must not be negative"),
        "{e}"
    );
    let e = build_err::<2>(
        r#"type = "half_space"
point = [0.0, 0.0]
normal = [0.0, 0]"#,
        params,
    );
    assert!(e.starts_with("wall.shape.normal:"), "{e}");
    let e = build_err::<2>("type = \"union\"\nchildren = []", params);
    assert!(e.starts_with("wall.shape.children:"), "{e}");
    // custom path prefix
    let shape: ShapeSpec = toml::from_str("type = \"expr\"\nf = \"q\"").unwrap();
    let e = build_wall_at::<2>(&shape, Params::new(), "walls[2].shape").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("walls[2].shape.f: unknown variable `q`"),
        "{e}"
    );
}
