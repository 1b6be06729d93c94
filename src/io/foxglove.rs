//! Foxglove's `foxglove.PointCloud` protobuf message for the particle field, used by the
//! Zenoh frames (`imps serve`) and, later, the MCAP log.
//!
//! The message structs are declared here with `prost` to match Foxglove's `.proto` files
//! field for field (same names, numbers and types: `foxglove/PointCloud.proto`,
//! `PackedElementField.proto`, `Pose.proto`, `Vector3.proto`, `Quaternion.proto` and
//! `google/protobuf/timestamp.proto`), so any protobuf decoder with Foxglove's schemas (for
//! Python: the `foxglove-schemas-protobuf` package) reads them.
//!
//! One point per fluid particle, every field `FLOAT64` (nothing is rounded), in this
//! order with a stride of 64 bytes, little-endian:
//! `x, y, z, vx, vy, vz, pressure, number_density` (`z = vz = 0` in 2D). `timestamp` is
//! the simulation time, `frame_id` is `"world"`, and `pose` is the identity.

use super::Frame;
use prost::Message;

/// `google.protobuf.Timestamp`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Timestamp {
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

/// `foxglove.Vector3`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Vector3 {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Quaternion {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
    #[prost(double, tag = "4")]
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Pose {
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

/// `foxglove.PackedElementField.NumericType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum NumericType {
    Unknown = 0,
    Uint8 = 1,
    Int8 = 2,
    Uint16 = 3,
    Int16 = 4,
    Uint32 = 5,
    Int32 = 6,
    Float32 = 7,
    Float64 = 8,
}

/// `foxglove.PackedElementField`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PackedElementField {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(fixed32, tag = "2")]
    pub offset: u32,
    #[prost(enumeration = "NumericType", tag = "3")]
    pub r#type: i32,
}

/// `foxglove.PointCloud`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PointCloud {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub frame_id: String,
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
    #[prost(fixed32, tag = "4")]
    pub point_stride: u32,
    #[prost(message, repeated, tag = "5")]
    pub fields: Vec<PackedElementField>,
    #[prost(bytes = "vec", tag = "6")]
    pub data: Vec<u8>,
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

/// A simulation time as a protobuf timestamp.
pub fn timestamp(t: f64) -> Timestamp {
    let t = if t.is_finite() { t.max(0.0) } else { 0.0 };
    let seconds = t.floor();
    let nanos = ((t - seconds) * 1e9).round().min(999_999_999.0);
    Timestamp {
        seconds: seconds as i64,
        nanos: nanos as i32,
    }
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
        pose: Some(Pose {
            position: Some(Vector3::default()),
            orientation: Some(Quaternion {
                w: 1.0,
                ..Default::default()
            }),
        }),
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
        data,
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
        assert_eq!(
            pc.timestamp,
            Some(Timestamp {
                seconds: 1,
                nanos: 250_000_000
            })
        );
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
