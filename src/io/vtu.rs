//! ParaView files (`--vtu DIR`, `docs/logs.md`, "ParaView files"): one VTK XML
//! UnstructuredGrid file per frame, `DIR/<case>_<step>.vtu` (the step zero-padded to six
//! digits), and a time index `DIR/<case>.pvd` (a VTK `Collection` whose `DataSet` entries
//! carry the simulation time as `timestep`), so ParaView opens a run as a time series.
//!
//! Each `.vtu` holds every fluid particle as a point (2D: `z = 0`) and as one `VTK_VERTEX`
//! cell, with the point data `velocity` (3 components, 2D: `vz = 0`), `pressure`,
//! `number_density` (Float64), `free_surface` (UInt8, 0 or 1: [`Particles::surface`]) and
//! `id` (UInt32: [`Particles::id`]), and the field data `TimeValue` (which ParaView reads
//! as the time of a lone `.vtu`) and `step`. The files are written when
//! [`Sink::frame`] is called (every `output.interval` steps) and once more by
//! [`Sink::finish`] when the last step had no frame, so the final state, also of a failed
//! run, is always the last entry. Each file is written to a `.partial` file and renamed
//! when whole, and the `.pvd` is rewritten complete after every frame, so the directory
//! is a valid time series at any moment, after a failed run too. The `.pvd` lists this
//! run's frames only.
//!
//! The format is written here, by a small writer, not with the `vtkio` crate: its last
//! release is 0.6.3 (2021, on nom 3 and quick-xml 0.22), 0.7 exists only as release
//! candidates, and it writes no `.pvd`. The arrays are `format="binary"`: each is the
//! base64 encoding of a `UInt64` byte count followed by the little-endian values
//! (`header_type="UInt64"`, header and data encoded as one stream, as VTK writes
//! uncompressed inline data), so every `f64` is kept bit for bit at 4/3 of its 8 bytes
//! (11 characters), where `format="ascii"` at full precision takes up to 24 and must be
//! parsed back: 279 KB a frame of the paper's case (2420 particles, 115 bytes a
//! particle) against 350 KB. The base64 encoder is the few lines below rather than a
//! dependency.

use super::summary::Summary;
use super::{Frame, RunInfo, Sink, SinkResult};
use crate::mps::Particles;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

/// VTK's cell type of a single point.
const VTK_VERTEX: u8 = 1;

/// Writes a run's frames as `.vtu` files and their time index as a `.pvd` (see the module
/// documentation).
pub struct VtuSink {
    dir: PathBuf,
    /// The stem of the file names: the case name, with characters other than ASCII
    /// letters, digits, `-`, `_` and `.` replaced by `_`.
    stem: String,
    /// The frames written: time and file name (relative to `dir`).
    entries: Vec<(f64, String)>,
    last_step: Option<usize>,
    /// The bytes of the file being written and of one array (kept between frames).
    out: Vec<u8>,
    raw: Vec<u8>,
}

impl VtuSink {
    /// A sink writing into `dir` (created, with its parents, when the run begins).
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            stem: "run".into(),
            entries: Vec::new(),
            last_step: None,
            out: Vec::new(),
            raw: Vec::new(),
        }
    }

    /// The time index, `DIR/<case>.pvd`.
    pub fn pvd_path(&self) -> PathBuf {
        self.dir.join(format!("{}.pvd", self.stem))
    }

    /// The frames written so far: simulation time and the `.vtu` path.
    pub fn frames(&self) -> impl Iterator<Item = (f64, PathBuf)> + '_ {
        self.entries.iter().map(|(t, f)| (*t, self.dir.join(f)))
    }

    fn write_frame<const D: usize>(&mut self, frame: &Frame<D>) -> SinkResult {
        let name = format!("{}_{:06}.vtu", self.stem, frame.step);
        let path = self.dir.join(&name);
        self.out.clear();
        vtu_bytes(&mut self.out, &mut self.raw, frame)?;
        write_whole(&path, &self.out)?;
        self.entries.push((frame.time, name));
        self.last_step = Some(frame.step);
        let pvd = pvd_text(&self.entries);
        write_whole(&self.pvd_path(), pvd.as_bytes())
    }
}

/// `name` with every character but ASCII letters, digits, `-`, `_` and `.` replaced by
/// `_` (a file-name stem that needs no escaping in XML either).
fn file_stem(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "run".into()
    } else {
        s
    }
}

/// Write `bytes` to `path` through `path.partial`, renamed when whole; errors name the
/// file.
fn write_whole(path: &Path, bytes: &[u8]) -> SinkResult {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| format!("cannot write {}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .map_err(|e| format!("cannot rename {} to {}: {e}", tmp.display(), path.display()))?;
    Ok(())
}

impl<const D: usize> Sink<D> for VtuSink {
    fn name(&self) -> String {
        format!("vtu {}", self.dir.display())
    }

    fn begin(&mut self, info: &RunInfo) -> SinkResult {
        self.stem = file_stem(&info.case);
        std::fs::create_dir_all(&self.dir)
            .map_err(|e| format!("cannot create directory {}: {e}", self.dir.display()))?;
        Ok(())
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        self.write_frame(frame)
    }

    fn finish(&mut self, frame: &Frame<D>, _summary: &Summary) -> SinkResult {
        if self.last_step == Some(frame.step) {
            return Ok(());
        }
        self.write_frame(frame)
    }
}

/// The `.pvd` time index of `entries` (time, file name relative to the `.pvd`).
pub fn pvd_text(entries: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" \
         byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (time, file) in entries {
        // `{:?}` prints the shortest decimal that reads back as the same f64.
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{time:?}\" group=\"\" part=\"0\" file=\"{}\"/>",
            xml_escape(file)
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    s
}

/// `s` escaped for an XML attribute value.
pub(crate) fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The `.vtu` file of `frame`, appended to `out` (`raw` is scratch space for one array).
/// Fails only when the particle count does not fit the `Int64` cell arrays.
pub fn vtu_bytes<const D: usize>(
    out: &mut Vec<u8>,
    raw: &mut Vec<u8>,
    frame: &Frame<D>,
) -> io::Result<()> {
    let p: &Particles<D> = frame.particles;
    let n = p.len();
    let n64 = i64::try_from(n)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "too many particles"))?;
    let head = format!(
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n  <UnstructuredGrid>\n    <FieldData>\n      \
         <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" \
         format=\"ascii\">{:?}</DataArray>\n      \
         <DataArray type=\"Int64\" Name=\"step\" NumberOfTuples=\"1\" \
         format=\"ascii\">{}</DataArray>\n    </FieldData>\n    \
         <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      \
         <PointData Scalars=\"pressure\" Vectors=\"velocity\">\n",
        frame.time, frame.step
    );
    out.extend_from_slice(head.as_bytes());
    let vec3 = |raw: &mut Vec<u8>, v: &[crate::geometry::Vector<D>]| {
        for x in v {
            for k in 0..3 {
                let c = if k < D { x[k] } else { 0.0 };
                raw.extend_from_slice(&c.to_le_bytes());
            }
        }
    };
    data_array(out, raw, "Float64", "velocity", 3, |r| vec3(r, &p.velocity));
    data_array(out, raw, "Float64", "pressure", 1, |r| {
        p.pressure
            .iter()
            .for_each(|x| r.extend_from_slice(&x.to_le_bytes()))
    });
    data_array(out, raw, "Float64", "number_density", 1, |r| {
        p.number_density
            .iter()
            .for_each(|x| r.extend_from_slice(&x.to_le_bytes()))
    });
    data_array(out, raw, "UInt8", "free_surface", 1, |r| {
        r.extend(p.surface.iter().map(|&s| u8::from(s)))
    });
    data_array(out, raw, "UInt32", "id", 1, |r| {
        p.id.iter()
            .for_each(|x| r.extend_from_slice(&x.to_le_bytes()))
    });
    out.extend_from_slice(b"      </PointData>\n      <Points>\n");
    data_array(out, raw, "Float64", "Points", 3, |r| vec3(r, &p.position));
    out.extend_from_slice(b"      </Points>\n      <Cells>\n");
    data_array(out, raw, "Int64", "connectivity", 1, |r| {
        (0..n64).for_each(|i| r.extend_from_slice(&i.to_le_bytes()))
    });
    data_array(out, raw, "Int64", "offsets", 1, |r| {
        (1..=n64).for_each(|i| r.extend_from_slice(&i.to_le_bytes()))
    });
    data_array(out, raw, "UInt8", "types", 1, |r| {
        r.resize(r.len() + n, VTK_VERTEX)
    });
    out.extend_from_slice(b"      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    Ok(())
}

/// One `format="binary"` DataArray: `fill` appends the little-endian values to the
/// (cleared) `raw`, which is written base64-encoded after its `UInt64` byte count.
fn data_array(
    out: &mut Vec<u8>,
    raw: &mut Vec<u8>,
    ty: &str,
    name: &str,
    components: usize,
    fill: impl FnOnce(&mut Vec<u8>),
) {
    raw.clear();
    raw.extend_from_slice(&[0; 8]);
    fill(raw);
    let bytes = (raw.len() - 8) as u64;
    raw[..8].copy_from_slice(&bytes.to_le_bytes());
    let comps = if components > 1 {
        format!(" NumberOfComponents=\"{components}\"")
    } else {
        String::new()
    };
    out.extend_from_slice(
        format!(
            "        <DataArray type=\"{ty}\" Name=\"{name}\"{comps} format=\"binary\">\n          "
        )
        .as_bytes(),
    );
    base64_encode(raw, out);
    out.extend_from_slice(b"\n        </DataArray>\n");
}

/// Standard base64 (RFC 4648, with padding) of `bytes`, appended to `out`.
fn base64_encode(bytes: &[u8], out: &mut Vec<u8>) {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    out.reserve(bytes.len().div_ceil(3) * 4);
    let mut chunks = bytes.chunks_exact(3);
    for c in &mut chunks {
        let v = u32::from(c[0]) << 16 | u32::from(c[1]) << 8 | u32::from(c[2]);
        out.extend([18, 12, 6, 0].map(|s| ALPHABET[(v >> s) as usize & 63]));
    }
    match *chunks.remainder() {
        [a] => {
            let v = u32::from(a) << 16;
            out.extend([
                ALPHABET[(v >> 18) as usize & 63],
                ALPHABET[(v >> 12) as usize & 63],
                b'=',
                b'=',
            ]);
        }
        [a, b] => {
            let v = u32::from(a) << 16 | u32::from(b) << 8;
            out.extend([
                ALPHABET[(v >> 18) as usize & 63],
                ALPHABET[(v >> 12) as usize & 63],
                ALPHABET[(v >> 6) as usize & 63],
                b'=',
            ]);
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vector;

    fn b64(s: &[u8]) -> String {
        let mut out = Vec::new();
        base64_encode(s, &mut out);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn base64_matches_the_rfc_4648_vectors() {
        // RFC 4648, section 10.
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(b64(plain.as_bytes()), coded, "{plain:?}");
        }
        // Every byte value in each position of a group.
        let all: Vec<u8> = (0..=255).collect();
        assert_eq!(&b64(&all)[..8], "AAECAwQF");
        assert!(b64(&all).ends_with("/P3+/w=="));
    }

    #[test]
    fn file_stems_are_safe() {
        assert_eq!(file_stem("hydrostatic_circle"), "hydrostatic_circle");
        assert_eq!(file_stem("a b/c\"<d>"), "a_b_c__d_");
        assert_eq!(file_stem(""), "run");
    }

    #[test]
    fn the_pvd_lists_times_and_escaped_files() {
        let t = pvd_text(&[(0.1, "a_000001.vtu".into()), (1e-20, "x&y.vtu".into())]);
        assert!(
            t.contains("<DataSet timestep=\"0.1\" group=\"\" part=\"0\" file=\"a_000001.vtu\"/>")
        );
        assert!(t.contains("timestep=\"1e-20\""));
        assert!(t.contains("file=\"x&amp;y.vtu\""));
        assert!(t.ends_with("</Collection>\n</VTKFile>\n"));
    }

    /// The byte-count header and the values of the `id` array of a 2-particle frame, and
    /// the 2D points padded with `z = 0`.
    #[test]
    fn arrays_carry_their_byte_count_and_values() {
        let mut p = Particles::<2>::at_rest(vec![Vector::<2>::new(1.0, 2.0); 2]);
        p.id = vec![7, 9];
        let frame = Frame {
            step: 3,
            time: 0.25,
            particles: &p,
        };
        let (mut out, mut raw) = (Vec::new(), Vec::new());
        vtu_bytes(&mut out, &mut raw, &frame).unwrap();
        let text = String::from_utf8(out).unwrap();
        let array = |name: &str| {
            let at = text.find(&format!("Name=\"{name}\"")).unwrap();
            let body = &text[at..];
            let start = body.find('>').unwrap() + 1;
            let end = body.find("</DataArray>").unwrap();
            body[start..end].trim().to_string()
        };
        let mut want = 8u64.to_le_bytes().to_vec();
        want.extend(7u32.to_le_bytes());
        want.extend(9u32.to_le_bytes());
        assert_eq!(array("id"), b64(&want));
        let mut want = 48u64.to_le_bytes().to_vec();
        for _ in 0..2 {
            for c in [1.0f64, 2.0, 0.0] {
                want.extend(c.to_le_bytes());
            }
        }
        assert_eq!(array("Points"), b64(&want));
        assert_eq!(array("TimeValue"), "0.25");
        assert_eq!(array("step"), "3");
        assert!(text.contains("<Piece NumberOfPoints=\"2\" NumberOfCells=\"2\">"));
    }
}
