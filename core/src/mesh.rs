//! Reading the vertices of collision meshes (STL, binary or ASCII, and Wavefront OBJ), whole or
//! by convex piece. Only the vertices matter: the model keeps the convex hull of each piece.

use std::io::Read;
use std::path::Path;

use nalgebra::Point3;

use crate::error::{Error, Result};

/// The largest collision mesh file read, in bytes (64 MiB). A collision mesh is a coarse
/// envelope: robot descriptions ship them at well under 1 MB.
pub const MAX_MESH_BYTES: u64 = 64 << 20;

/// The most triangles of one STL collision mesh (50,000; an OBJ may have three vertex records
/// per triangle, 150,000). Robot descriptions ship collision meshes of a few thousand.
pub const MAX_MESH_TRIANGLES: usize = 50_000;

/// The most distinct vertices of one mesh that are hulled (30,000). parry's hull grows faster
/// than linearly with the points on it: measured here, 40,000 points on a sphere take 0.56 s,
/// 600,000 take 80 s.
pub const MAX_HULL_POINTS: usize = 30_000;

/// The vertices of a mesh file and the pieces they make.
struct MeshData {
    /// Every vertex record, in file order.
    points: Vec<Point3<f64>>,
    /// Each piece as indices into `points`: an OBJ's objects or groups (`o`, `g`) by the
    /// vertices their faces use, an STL's connected components (triangles that share a vertex).
    pieces: Vec<Vec<usize>>,
}

/// Reads every vertex of the mesh at `path`, chosen by its extension (`.stl`, `.obj`).
///
/// # Errors
/// [`Error::Mesh`] naming the file for a missing or unreadable file, one that is not a regular
/// file (a FIFO or a device is never opened, so nothing blocks), one beyond [`MAX_MESH_BYTES`]
/// or [`MAX_MESH_TRIANGLES`], an unknown extension, a malformed file, or one with fewer than
/// four vertices.
pub fn read_vertices(path: &Path) -> Result<Vec<Point3<f64>>> {
    Ok(read_mesh(path)?.points)
}

/// Reads the mesh at `path` as its pieces, each the list of its vertices: the objects or groups
/// of an OBJ file (`o` and `g` lines; the vertices each one's faces use), the connected
/// components of an STL file (triangles joined where they share a vertex exactly). An OBJ
/// without faces is one piece of all its vertices.
///
/// # Errors
/// As [`read_vertices`], and for an OBJ face that names a vertex the file does not have.
pub fn read_pieces(path: &Path) -> Result<Vec<Vec<Point3<f64>>>> {
    let mesh = read_mesh(path)?;
    Ok(mesh
        .pieces
        .iter()
        .map(|piece| piece.iter().map(|&i| mesh.points[i]).collect())
        .collect())
}

fn read_mesh(path: &Path) -> Result<MeshData> {
    let fail = |reason: String| Error::Mesh {
        path: path.display().to_string(),
        reason,
    };
    let bytes = read_regular_file(path, MAX_MESH_BYTES).map_err(fail)?;
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let mesh = match extension.as_deref() {
        Some("stl") => {
            let points = read_stl(&bytes).map_err(fail)?;
            let pieces = stl_components(&points);
            MeshData { points, pieces }
        }
        Some("obj") => read_obj(&bytes).map_err(fail)?,
        other => {
            return Err(fail(format!(
                "unsupported mesh format {:?} (STL and OBJ are)",
                other.unwrap_or("")
            )))
        }
    };
    let points = &mesh.points;
    if points.len() < 4 {
        return Err(fail(format!(
            "has {} vertices; a collision mesh needs at least 4",
            points.len()
        )));
    }
    if points
        .iter()
        .any(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(fail("has a vertex that is not finite".into()));
    }
    Ok(mesh)
}

/// The connected components of an STL's triangles (vertex records `3 t .. 3 t + 3`), joined
/// where they share a vertex bit for bit; each as the indices of its vertex records.
fn stl_components(points: &[Point3<f64>]) -> Vec<Vec<usize>> {
    let triangles = points.len() / 3;
    let mut parent: Vec<usize> = (0..triangles).collect();
    fn root(parent: &mut [usize], mut t: usize) -> usize {
        while parent[t] != t {
            parent[t] = parent[parent[t]];
            t = parent[t];
        }
        t
    }
    let mut first_triangle: std::collections::HashMap<[u64; 3], usize> =
        std::collections::HashMap::with_capacity(points.len());
    for (i, p) in points.iter().enumerate().take(3 * triangles) {
        let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        let t = i / 3;
        let other = *first_triangle.entry(key).or_insert(t);
        let (a, b) = (root(&mut parent, t), root(&mut parent, other));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut piece_of_root = std::collections::HashMap::new();
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    for t in 0..triangles {
        let r = root(&mut parent, t);
        let piece = *piece_of_root.entry(r).or_insert_with(|| {
            pieces.push(Vec::new());
            pieces.len() - 1
        });
        pieces[piece].extend(3 * t..3 * t + 3);
    }
    pieces
}

/// Whether `points` span a volume: not all (nearly) on one plane, relative to their extent.
///
/// # Behavior
/// Takes the point farthest from the first, then the one farthest from the line through
/// those two, then the one farthest from their plane; the points span a volume when that last
/// distance exceeds `1e-9` times the extent. Fewer than four points span none.
pub fn spans_volume(points: &[Point3<f64>]) -> bool {
    let Some(first) = points.first() else {
        return false;
    };
    let farthest = |score: &dyn Fn(&Point3<f64>) -> f64| {
        points
            .iter()
            .map(|p| (score(p), *p))
            .fold((0.0, *first), |best, c| if c.0 > best.0 { c } else { best })
    };
    let (extent, second) = farthest(&|p| (p - first).norm());
    // `extent` is finite for finite points; zero when they all coincide.
    if extent <= 0.0 || extent.is_nan() {
        return false;
    }
    let direction = (second - first) / extent;
    let (_, third) = farthest(&|p| (p - first).cross(&direction).norm());
    let normal = (second - first).cross(&(third - first));
    let Some(normal) = nalgebra::Unit::try_new(normal, extent * extent * 1e-18) else {
        return false;
    };
    let (height, _) = farthest(&|p| (p - first).dot(&normal).abs());
    height > 1e-9 * extent
}

/// Reads the regular file at `path` if it holds at most `max_bytes`; anything else (a FIFO, a
/// device, a folder) is refused without being opened.
pub(crate) fn read_regular_file(
    path: &Path,
    max_bytes: u64,
) -> std::result::Result<Vec<u8>, String> {
    let metadata = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !metadata.is_file() {
        return Err("not a regular file".into());
    }
    if metadata.len() > max_bytes {
        return Err(format!(
            "{} bytes; at most {max_bytes} bytes are read",
            metadata.len()
        ));
    }
    let mut bytes = Vec::with_capacity(metadata.len() as usize);
    // `take`: the file may grow between the size check and the read.
    std::fs::File::open(path)
        .and_then(|f| f.take(max_bytes + 1).read_to_end(&mut bytes))
        .map_err(|e| e.to_string())?;
    if bytes.len() as u64 > max_bytes {
        return Err(format!(
            "more than {max_bytes} bytes; at most {max_bytes} bytes are read"
        ));
    }
    Ok(bytes)
}

fn too_many_vertices(count: usize) -> String {
    format!(
        "more than {count} vertices; at most {} vertices are read",
        3 * MAX_MESH_TRIANGLES
    )
}

fn read_obj(bytes: &[u8]) -> std::result::Result<MeshData, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut points = Vec::new();
    let mut pieces: Vec<Vec<usize>> = vec![Vec::new()];
    for (number, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {}
            // A new object or group starts a new piece (once the current one has faces).
            Some("o" | "g") => {
                if pieces.last().is_some_and(|p| !p.is_empty()) {
                    pieces.push(Vec::new());
                }
                continue;
            }
            Some("f") => {
                for word in words {
                    let index = word.split('/').next().unwrap_or("");
                    let index: i64 = index
                        .parse()
                        .map_err(|e| format!("line {}: bad face index: {e}", number + 1))?;
                    // 1-based, or negative: counted back from the last vertex so far.
                    let resolved = if index > 0 {
                        index - 1
                    } else {
                        points.len() as i64 + index
                    };
                    if index == 0 || resolved < 0 || resolved >= points.len() as i64 {
                        return Err(format!(
                            "line {}: face index {index} names no vertex ({} so far)",
                            number + 1,
                            points.len()
                        ));
                    }
                    pieces
                        .last_mut()
                        .expect("pieces start with one")
                        .push(resolved as usize);
                }
                continue;
            }
            _ => continue,
        }
        let coords: Vec<f64> = words
            .take(3)
            .map(str::parse)
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| format!("line {}: bad vertex: {e}", number + 1))?;
        if coords.len() != 3 {
            return Err(format!("line {}: a vertex needs x, y and z", number + 1));
        }
        if points.len() == 3 * MAX_MESH_TRIANGLES {
            return Err(too_many_vertices(points.len()));
        }
        points.push(Point3::new(coords[0], coords[1], coords[2]));
    }
    pieces.retain(|p| !p.is_empty());
    for piece in &mut pieces {
        piece.sort_unstable();
        piece.dedup();
    }
    if pieces.is_empty() {
        pieces.push((0..points.len()).collect());
    }
    Ok(MeshData { points, pieces })
}

fn read_stl(bytes: &[u8]) -> std::result::Result<Vec<Point3<f64>>, String> {
    // A binary STL is 80 bytes of header, a u32 count and 50 bytes per triangle. ASCII files
    // start with "solid", but so do some binary ones, so the size decides.
    if bytes.len() >= 84 {
        let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if count.checked_mul(50).and_then(|n| n.checked_add(84)) == Some(bytes.len()) {
            if count > MAX_MESH_TRIANGLES {
                return Err(format!(
                    "{count} triangles; at most {MAX_MESH_TRIANGLES} triangles are read"
                ));
            }
            let mut points = Vec::with_capacity(count * 3);
            for triangle in bytes[84..].chunks_exact(50) {
                for vertex in 0..3 {
                    let at = 12 + vertex * 12;
                    let f = |k: usize| {
                        let o = at + 4 * k;
                        f32::from_le_bytes([
                            triangle[o],
                            triangle[o + 1],
                            triangle[o + 2],
                            triangle[o + 3],
                        ]) as f64
                    };
                    points.push(Point3::new(f(0), f(1), f(2)));
                }
            }
            return Ok(points);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        "neither a binary STL (size does not match its count) nor ASCII".to_string()
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err("not an STL file (no 'solid' header, size does not match a binary one)".into());
    }
    let mut points = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() != Some("vertex") {
            continue;
        }
        let coords: Vec<f64> = words
            .take(3)
            .map(str::parse)
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| format!("line {}: bad vertex: {e}", number + 1))?;
        if coords.len() != 3 {
            return Err(format!("line {}: a vertex needs x, y and z", number + 1));
        }
        if points.len() == 3 * MAX_MESH_TRIANGLES {
            return Err(format!(
                "more than {MAX_MESH_TRIANGLES} triangles; at most {MAX_MESH_TRIANGLES} \
                 triangles are read"
            ));
        }
        points.push(Point3::new(coords[0], coords[1], coords[2]));
    }
    Ok(points)
}
