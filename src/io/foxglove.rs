//! Foxglove's messages for the particle field and the wall: `foxglove.PointCloud`, used by
//! the Zenoh frames (`imps serve`) and the MCAP log, and `foxglove.SceneUpdate` for the
//! wall in the MCAP log. The message types and their schemas (protobuf `FileDescriptorSet`s,
//! what an MCAP schema record carries) are Foxglove's own, from the `foxglove` crate
//! (`foxglove::schemas`), so any protobuf decoder with Foxglove's schemas (for Python: the
//! `foxglove-schemas-protobuf` package) reads them.
//!
//! One point per fluid particle, every field `FLOAT64` (nothing is rounded), in this
//! order with a stride of 72 bytes, little-endian:
//! `x, y, z, vx, vy, vz, pressure, number_density, id` (`z = vz = 0` in 2D). `timestamp`
//! is the simulation time, `frame_id` is `"world"`, and `pose` is the identity.

use super::wall_shape::WallShape;
use super::Frame;
use foxglove::schemas::{
    line_primitive, packed_element_field::NumericType, Color, LinePrimitive, PackedElementField,
    Point3, PointCloud, Pose, Quaternion, SceneEntity, SceneUpdate, Timestamp,
    TriangleListPrimitive, Vector3,
};
use foxglove::Encode;
use prost::Message;

/// The schema of a Foxglove message type: name, encoding (`protobuf`) and the
/// `FileDescriptorSet` bytes.
pub fn schema<T: Encode>() -> foxglove::Schema {
    T::get_schema().expect("Foxglove's message types have schemas")
}

/// The schema name (Zenoh encoding `application/protobuf;foxglove.PointCloud`, MCAP
/// schema name).
pub const POINT_CLOUD_SCHEMA: &str = "foxglove.PointCloud";

/// The point fields, in order, each a `FLOAT64` (`id`: the particle's stable id, exact as
/// a double).
pub const FIELDS: [&str; 9] = [
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "pressure",
    "number_density",
    "id",
];

/// Bytes per point.
pub const POINT_STRIDE: usize = 8 * FIELDS.len();

/// The scene-update schema name (MCAP schema name of the wall channel).
pub const SCENE_UPDATE_SCHEMA: &str = "foxglove.SceneUpdate";

/// A simulation time as a protobuf timestamp (clamped to `[0, 2^32)` s).
pub fn timestamp(t: f64) -> Timestamp {
    let ns = nanos(t);
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// A simulation time in whole nanoseconds (MCAP log times), clamped to `[0, 2^32)` s.
pub fn nanos(t: f64) -> u64 {
    let t = if t.is_finite() {
        t.clamp(0.0, 4.294_967_295e9)
    } else {
        0.0
    };
    (t * 1e9).round() as u64
}

/// The point cloud of a frame.
pub fn point_cloud<const D: usize>(frame: &Frame<D>) -> PointCloud {
    let p = frame.particles;
    let n = p.len();
    let mut data = Vec::with_capacity(n * POINT_STRIDE);
    for i in 0..n {
        let (x, v) = (&p.position[i], &p.velocity[i]);
        for k in 0..3 {
            data.extend_from_slice(&if k < D { x[k] } else { 0.0 }.to_le_bytes());
        }
        for k in 0..3 {
            data.extend_from_slice(&if k < D { v[k] } else { 0.0 }.to_le_bytes());
        }
        data.extend_from_slice(&p.pressure[i].to_le_bytes());
        data.extend_from_slice(&p.number_density[i].to_le_bytes());
        data.extend_from_slice(&f64::from(p.id[i]).to_le_bytes());
    }
    PointCloud {
        timestamp: Some(timestamp(frame.time)),
        frame_id: "world".to_string(),
        pose: Some(identity()),
        point_stride: POINT_STRIDE as u32,
        fields: FIELDS
            .iter()
            .enumerate()
            .map(|(k, name)| PackedElementField {
                name: name.to_string(),
                offset: (8 * k) as u32,
                r#type: NumericType::Float64 as i32,
            })
            .collect(),
        data: data.into(),
    }
}

fn identity() -> Pose {
    Pose {
        position: Some(Vector3::default()),
        orientation: Some(Quaternion {
            w: 1.0,
            ..Default::default()
        }),
    }
}

/// The wall's colour in the scene: grey.
const WALL_COLOR: Color = Color {
    r: 0.55,
    g: 0.55,
    b: 0.6,
    a: 1.0,
};

/// The wall at time `t` as a scene update replacing entity `wall` (frame `world`): 2D
/// contour lines as line strips (z = 0, 2 px wide), a 3D mesh as a triangle list.
pub fn wall_scene_update(shape: &WallShape, t: f64) -> SceneUpdate {
    let (mut lines, mut triangles) = (Vec::new(), Vec::new());
    match shape {
        WallShape::Lines(polylines) => {
            for line in polylines {
                lines.push(LinePrimitive {
                    r#type: line_primitive::Type::LineStrip as i32,
                    pose: Some(identity()),
                    thickness: 2.0,
                    scale_invariant: true,
                    points: line
                        .iter()
                        .map(|p| Point3 {
                            x: p[0],
                            y: p[1],
                            z: 0.0,
                        })
                        .collect(),
                    color: Some(WALL_COLOR),
                    ..Default::default()
                });
            }
        }
        WallShape::Mesh {
            vertices,
            triangles: tris,
            ..
        } => triangles.push(TriangleListPrimitive {
            pose: Some(identity()),
            points: vertices
                .iter()
                .map(|v| Point3 {
                    x: f64::from(v[0]),
                    y: f64::from(v[1]),
                    z: f64::from(v[2]),
                })
                .collect(),
            color: Some(Color {
                a: 0.35,
                ..WALL_COLOR
            }),
            indices: tris.iter().flatten().copied().collect(),
            ..Default::default()
        }),
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(t)),
            frame_id: "world".to_string(),
            id: "wall".to_string(),
            frame_locked: true,
            lines,
            triangles,
            ..Default::default()
        }],
    }
}

/// A frame encoded as a `foxglove.PointCloud` protobuf message.
pub fn encode_point_cloud<const D: usize>(frame: &Frame<D>) -> Vec<u8> {
    point_cloud(frame).encode_to_vec()
}

/// A decoded point cloud's columns by field name (for tests and readers of this
/// project's own frames): each a vector of one value per point.
pub fn columns(pc: &PointCloud) -> Result<Vec<(String, Vec<f64>)>, String> {
    let stride = pc.point_stride as usize;
    if stride == 0 || pc.data.len() % stride != 0 {
        return Err(format!(
            "data of {} bytes is not a whole number of {stride}-byte points",
            pc.data.len()
        ));
    }
    let n = pc.data.len() / stride;
    pc.fields
        .iter()
        .map(|f| {
            if f.r#type != NumericType::Float64 as i32 {
                return Err(format!("field `{}` is not FLOAT64", f.name));
            }
            let off = f.offset as usize;
            if off + 8 > stride {
                return Err(format!("field `{}` lies outside the point", f.name));
            }
            let col = (0..n)
                .map(|i| {
                    let b = &pc.data[i * stride + off..i * stride + off + 8];
                    f64::from_le_bytes(b.try_into().expect("8 bytes"))
                })
                .collect();
            Ok((f.name.clone(), col))
        })
        .collect()
}

/// Decode a `foxglove.PointCloud` message.
pub fn decode_point_cloud(bytes: &[u8]) -> Result<PointCloud, prost::DecodeError> {
    PointCloud::decode(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vector;
    use crate::mps::Particles;

    #[test]
    fn round_trip_2d() {
        let mut p = Particles::<2>::at_rest(vec![
            Vector::<2>::new(0.1, -0.2),
            Vector::<2>::new(0.3, 0.4),
        ]);
        p.velocity[1] = Vector::<2>::new(1.5, -2.5);
        p.pressure = vec![10.0, 20.5];
        p.number_density = vec![6.5, 7.25];
        let frame = Frame {
            step: 7,
            time: 1.25,
            particles: &p,
        };
        let pc = decode_point_cloud(&encode_point_cloud(&frame)).unwrap();
        assert_eq!(pc.point_stride, 72);
        assert_eq!(pc.timestamp, Some(Timestamp::new(1, 250_000_000)));
        let cols = columns(&pc).unwrap();
        let names: Vec<&str> = cols.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, FIELDS);
        assert_eq!(cols[0].1, [0.1, 0.3]);
        assert_eq!(cols[2].1, [0.0, 0.0]);
        assert_eq!(cols[3].1, [0.0, 1.5]);
        assert_eq!(cols[4].1, [0.0, -2.5]);
        assert_eq!(cols[6].1, [10.0, 20.5]);
        assert_eq!(cols[7].1, [6.5, 7.25]);
        assert_eq!(cols[8].1, [0.0, 1.0]);
    }
}
