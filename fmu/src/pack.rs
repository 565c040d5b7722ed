//! Packing the `.fmu` archives: a ZIP with `modelDescription.xml` at the root, the shared
//! library under `binaries/<platform>/linkavoid.so`, the robot file under `resources/` and a
//! generated `documentation/index.html`.
//!
//! The ZIP writer stores entries uncompressed ("store" is one of the two methods FMI 3.0.2
//! 2.5 allows, with deflate) with "version needed to extract" 2.0, forward slashes, no leading
//! `/` or `.`; it keeps the crate free of a compression dependency.

use std::fmt::Write as _;
use std::io::{self, Write};

use crate::instance::LAYOUT_FILE;
use crate::model_description::{model_description_of, FmiVersion, MODEL_IDENTIFIER};
use crate::variables::Table;

/// One file of an archive.
pub struct Entry {
    /// Path inside the archive, with `/`.
    pub name: String,
    pub data: Vec<u8>,
}

/// CRC-32 (IEEE 802.3, the ZIP checksum).
pub fn crc32(data: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, t) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *t = c;
    }
    !data.iter().fold(!0u32, |c, &b| {
        table[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8)
    })
}

/// Writes `entries` as a ZIP archive (stored, no compression) dated `dos_time`/`dos_date`.
///
/// # Errors
/// I/O errors of `out`, or an archive past the 4 GiB limit of plain ZIP.
pub fn write_zip(
    out: &mut impl Write,
    entries: &[Entry],
    dos_time: u16,
    dos_date: u16,
) -> io::Result<()> {
    let too_big = || io::Error::new(io::ErrorKind::InvalidInput, "archive too large for ZIP32");
    let mut central = Vec::new();
    let mut offset: u32 = 0;
    for e in entries {
        assert!(
            !e.name.starts_with('/') && !e.name.starts_with('.') && !e.name.contains('\\'),
            "bad archive path {}",
            e.name
        );
        let crc = crc32(&e.data);
        let size = u32::try_from(e.data.len()).map_err(|_| too_big())?;
        let name = e.name.as_bytes();
        let mut local = Vec::with_capacity(30 + name.len());
        local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        local.extend_from_slice(&20u16.to_le_bytes()); // version needed: 2.0
        local.extend_from_slice(&0u16.to_le_bytes()); // flags
        local.extend_from_slice(&0u16.to_le_bytes()); // method: stored
        local.extend_from_slice(&dos_time.to_le_bytes());
        local.extend_from_slice(&dos_date.to_le_bytes());
        local.extend_from_slice(&crc.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&size.to_le_bytes());
        local.extend_from_slice(&(name.len() as u16).to_le_bytes());
        local.extend_from_slice(&0u16.to_le_bytes()); // extra length
        local.extend_from_slice(name);
        out.write_all(&local)?;
        out.write_all(&e.data)?;

        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&(3u16 << 8 | 20).to_le_bytes()); // made by: Unix, 2.0
        central.extend_from_slice(&20u16.to_le_bytes());
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&0u16.to_le_bytes());
        central.extend_from_slice(&dos_time.to_le_bytes());
        central.extend_from_slice(&dos_date.to_le_bytes());
        central.extend_from_slice(&crc.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&size.to_le_bytes());
        central.extend_from_slice(&(name.len() as u16).to_le_bytes());
        central.extend_from_slice(&[0; 8]); // extra, comment, disk, internal attributes
        central.extend_from_slice(&(0o100_644u32 << 16).to_le_bytes()); // regular file, rw-r--r--
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name);

        offset = u32::try_from(local.len() + e.data.len())
            .ok()
            .and_then(|n| offset.checked_add(n))
            .ok_or_else(too_big)?;
    }
    out.write_all(&central)?;
    let n = u16::try_from(entries.len()).map_err(|_| too_big())?;
    let mut end = Vec::with_capacity(22);
    end.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    end.extend_from_slice(&[0; 4]); // disk numbers
    end.extend_from_slice(&n.to_le_bytes());
    end.extend_from_slice(&n.to_le_bytes());
    end.extend_from_slice(&(central.len() as u32).to_le_bytes());
    end.extend_from_slice(&offset.to_le_bytes());
    end.extend_from_slice(&0u16.to_le_bytes());
    out.write_all(&end)
}

/// The platform folder of the Linux x86-64 binary in each standard (FMI 2.0 2.3, FMI 3.0 2.5).
pub fn platform_folder(version: FmiVersion) -> &'static str {
    match version {
        FmiVersion::V2 => "linux64",
        FmiVersion::V3 => "x86_64-linux",
    }
}

/// The entries of one FMU of `table`'s layout (recorded in `resources/` as [`LAYOUT_FILE`]).
///
/// # Arguments
/// * `library` — the shared library's bytes (`liblinkavoid_fmu.so`).
/// * `resources` — (path with `/`, bytes) to place under `resources/`.
/// * `extra_binaries` — (platform folder, file name, bytes) built elsewhere, merged in.
/// * `generated_at` — ISO 8601 UTC time for `generationDateAndTime`.
pub fn fmu_entries(
    table: &'static Table,
    version: FmiVersion,
    library: &[u8],
    resources: &[(String, Vec<u8>)],
    extra_binaries: &[(String, String, Vec<u8>)],
    generated_at: &str,
) -> Vec<Entry> {
    let mut entries = vec![
        Entry {
            name: "modelDescription.xml".into(),
            data: model_description_of(table, version, Some(generated_at)).into_bytes(),
        },
        Entry {
            name: format!(
                "binaries/{}/{MODEL_IDENTIFIER}.so",
                platform_folder(version)
            ),
            data: library.to_vec(),
        },
    ];
    for (platform, file, data) in extra_binaries {
        entries.push(Entry {
            name: format!("binaries/{platform}/{file}"),
            data: data.clone(),
        });
    }
    for (file, data) in resources {
        entries.push(Entry {
            name: format!("resources/{file}"),
            data: data.clone(),
        });
    }
    entries.push(Entry {
        name: format!("resources/{LAYOUT_FILE}"),
        data: table.layout.to_json().into_bytes(),
    });
    entries.push(Entry {
        name: "documentation/index.html".into(),
        data: documentation(table, version).into_bytes(),
    });
    entries
}

/// A page listing the variables, generated from the table like the model descriptions.
fn documentation(table: &Table, version: FmiVersion) -> String {
    let mut h = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>linkavoid FMU</title></head><body>\n",
    );
    let _ = writeln!(
        h,
        "<h1>linkavoid ({})</h1>\n<p>Joint velocities that keep every link of the arm away from sphere obstacles while the end effector follows the task (null-space avoidance, eq. 26). The outputs at a communication point are computed by doStep from the inputs of the previous one.</p>",
        match version {
            FmiVersion::V2 => "FMI 2.0 co-simulation",
            FmiVersion::V3 => "FMI 3.0 co-simulation",
        }
    );
    let layout = &table.layout;
    let _ = writeln!(
        h,
        "<p>Robot: {} (end effector: {}), {} joints; up to {} obstacles.</p>",
        layout.robot_file.replace('<', "&lt;"),
        layout
            .tip_link
            .as_deref()
            .unwrap_or("the only leaf")
            .replace('<', "&lt;"),
        layout.joints,
        layout.obstacles
    );
    h.push_str("<table border=\"1\"><tr><th>name</th><th>size</th><th>causality</th><th>unit</th><th>description</th></tr>\n");
    for v in &table.variables {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{:?}</td><td>{:?}</td><td>{}</td><td>{}</td></tr>",
            v.name,
            v.dims,
            v.causality,
            v.unit.unwrap_or(""),
            v.description.replace('<', "&lt;")
        );
    }
    h.push_str("</table></body></html>\n");
    h
}

/// (DOS time, DOS date, ISO 8601) of `unix_seconds` (UTC).
pub fn timestamps(unix_seconds: u64) -> (u16, u16, String) {
    let days = (unix_seconds / 86_400) as i64;
    let secs = unix_seconds % 86_400;
    let (hour, minute, second) = (secs / 3600, secs % 3600 / 60, secs % 60);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let dos_time = ((hour << 11) | (minute << 5) | (second / 2)) as u16;
    let dos_date = ((((year - 1980).max(0)) << 9) | (month << 5) | day) as u16;
    let iso = format!("{year:04}-{month:02}-{day:02}T{hour:02}:{minute:02}:{second:02}Z");
    (dos_time, dos_date, iso)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn timestamps_of_a_known_instant() {
        // 2024-02-29T12:34:56Z
        let (_, _, iso) = timestamps(1_709_210_096);
        assert_eq!(iso, "2024-02-29T12:34:56Z");
    }
}
