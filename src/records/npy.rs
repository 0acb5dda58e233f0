//! `.npy` reading and writing (NumPy format 1.0/2.0/3.0), done here rather than through npyz
//! so that a malformed or truncated file can only give an error, never a panic: the header is
//! parsed by hand, the declared size is checked against the bytes present before any data is
//! read. Accepted: float32/float64 of either byte order, shape `(n,)`, `(n, 1)` or `(1, n)`.

use std::path::Path;

use super::RecordError;

const MAGIC: &[u8] = b"\x93NUMPY";

fn err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Npy {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// The header text of an in-memory `.npy` and where its data starts.
fn header_text<'a>(path: &Path, bytes: &'a [u8]) -> Result<(&'a str, usize), RecordError> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(err(path, "bad magic: not an .npy file"));
    }
    let major = bytes[6];
    let (hlen, hstart) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(err(path, "truncated header"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12usize,
            )
        }
        v => return Err(err(path, format!("unsupported format version {v}"))),
    };
    let data_start = hstart
        .checked_add(hlen)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            err(
                path,
                format!(
                    "truncated header: declares {hlen} header bytes, file has {}",
                    bytes.len()
                ),
            )
        })?;
    let header = std::str::from_utf8(&bytes[hstart..data_start])
        .map_err(|_| err(path, "header is not text"))?;

    Ok((header, data_start))
}

/// The `need` data bytes at `data_start` as f64 (float32 or float64 of the byte order).
fn decode_data(
    bytes: &[u8],
    data_start: usize,
    need: usize,
    size: usize,
    little: bool,
) -> Vec<f64> {
    let data = &bytes[data_start..data_start + need];
    if size == 4 {
        data.chunks_exact(4)
            .map(|c| {
                let a = [c[0], c[1], c[2], c[3]];
                (if little {
                    f32::from_le_bytes(a)
                } else {
                    f32::from_be_bytes(a)
                }) as f64
            })
            .collect()
    } else {
        data.chunks_exact(8)
            .map(|c| {
                let a = [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]];
                if little {
                    f64::from_le_bytes(a)
                } else {
                    f64::from_be_bytes(a)
                }
            })
            .collect()
    }
}

/// Decode an in-memory `.npy` into f64 samples. Extra bytes after the data give a warning.
pub(crate) fn parse(
    path: &Path,
    bytes: &[u8],
    warnings: &mut Vec<String>,
) -> Result<Vec<f64>, RecordError> {
    let (header, data_start) = header_text(path, bytes)?;
    // the header as shown in a message: one line, not too long (it comes from the file)
    let shown = {
        let h = super::error::one_line(header.trim());
        if h.chars().count() > 160 {
            format!("{}…", h.chars().take(160).collect::<String>())
        } else {
            h
        }
    };
    let descr = dict_str(header, "descr")
        .ok_or_else(|| err(path, format!("header has no 'descr': {shown}")))?;
    let fortran = dict_raw(header, "fortran_order")
        .map(|v| v.starts_with("True"))
        .unwrap_or(false);
    let shape = dict_shape(header)
        .ok_or_else(|| err(path, format!("header has no readable 'shape': {shown}")))?;

    let (little, size) = match descr.as_str() {
        "<f4" | "=f4" => (true, 4usize),
        "<f8" | "=f8" => (true, 8),
        ">f4" => (false, 4),
        ">f8" => (false, 8),
        d => {
            return Err(err(
                path,
                format!(
                    "dtype {d:?} not supported: expected float32 or float64 (e.g. '<f4', '<f8')"
                ),
            ))
        }
    };
    let n = match shape.as_slice() {
        [n] => *n,
        [n, 1] | [1, n] => *n,
        [] => return Err(err(path, "is a 0-d scalar, expected a 1-D array")),
        s => {
            return Err(err(
                path,
                format!("shape {s:?} is not 1-D (only (n,), (n, 1) or (1, n) are accepted)"),
            ))
        }
    };
    let _ = fortran; // with one column the C and Fortran layouts are the same bytes
    let need = n
        .checked_mul(size)
        .ok_or_else(|| err(path, format!("header declares an impossible {n} elements")))?;
    let have = bytes.len() - data_start;
    if have < need {
        return Err(err(
            path,
            format!(
                "truncated: header declares {n} elements ({need} bytes) but the file holds {have} data bytes"
            ),
        ));
    }
    if n > super::validate::MAX_SAMPLES {
        return Err(RecordError::TooLarge {
            path: path.to_path_buf(),
            msg: format!(
                "npy header declares {n} elements, above the limit of {} samples per record",
                super::validate::MAX_SAMPLES
            ),
        });
    }
    if have > need {
        warnings.push(format!(
            "{}: npy has {} bytes after the {n} declared elements (ignored)",
            path.display(),
            have - need
        ));
    }
    Ok(decode_data(bytes, data_start, need, size, little))
}

/// Raw text after `'key':` in a Python dict literal.
fn dict_raw<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    for q in ['\'', '"'] {
        let pat = format!("{q}{key}{q}");
        if let Some(i) = header.find(&pat) {
            let rest = &header[i + pat.len()..];
            let rest = rest.trim_start().strip_prefix(':')?;
            return Some(rest.trim_start());
        }
    }
    None
}

fn dict_str(header: &str, key: &str) -> Option<String> {
    let v = dict_raw(header, key)?;
    let q = v.chars().next()?;
    if q != '\'' && q != '"' {
        return None;
    }
    let end = v[1..].find(q)?;
    Some(v[1..1 + end].to_string())
}

fn dict_shape(header: &str) -> Option<Vec<usize>> {
    let v = dict_raw(header, "shape")?.strip_prefix('(')?;
    let end = v.find(')')?;
    v[..end]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<usize>().ok())
        .collect()
}

fn header_bytes(descr: &str, n: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({n},), }}");
    // magic(6) + version(2) + len(2) + dict + padding + '\n' ≡ 0 (mod 64)
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = Vec::with_capacity(unpadded + pad);
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&[1, 0]);
    let hlen = (dict.len() + pad + 1) as u16;
    h.extend_from_slice(&hlen.to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

/// Encode samples as a little-endian float32 `.npy`.
pub(crate) fn encode_f32(samples: &[f64]) -> Vec<u8> {
    let mut b = header_bytes("<f4", samples.len());
    b.reserve(samples.len() * 4);
    for &x in samples {
        b.extend_from_slice(&(x as f32).to_le_bytes());
    }
    b
}

/// Encode samples as a little-endian float64 `.npy`.
pub(crate) fn encode_f64(samples: &[f64]) -> Vec<u8> {
    let mut b = header_bytes("<f8", samples.len());
    b.reserve(samples.len() * 8);
    for &x in samples {
        b.extend_from_slice(&x.to_le_bytes());
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_header(major: u8, dict: &str, data: &[u8]) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[major, 0]);
        if major == 1 {
            b.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        } else {
            b.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        }
        b.extend_from_slice(dict.as_bytes());
        b.extend_from_slice(data);
        b
    }

    #[test]
    fn header_variants() {
        let data: Vec<u8> = [1.0f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let p = Path::new("x.npy");
        let mut w = Vec::new();
        for (major, dict) in [
            (
                1,
                "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }\n",
            ),
            (
                2,
                "{\"descr\": \"<f4\", \"fortran_order\": True, \"shape\": (2L,)}\n",
            ),
            (
                3,
                "{'shape': (2, 1), 'descr': '=f4', 'fortran_order': False}\n",
            ),
        ] {
            let b = with_header(major, dict, &data);
            assert_eq!(parse(p, &b, &mut w).unwrap(), vec![1.0, 2.0], "{dict}");
        }
        assert!(w.is_empty());
        let mut extra = data.clone();
        extra.extend_from_slice(&[0, 0]);
        let b = with_header(
            1,
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }\n",
            &extra,
        );
        assert_eq!(parse(p, &b, &mut w).unwrap().len(), 2);
        assert_eq!(w.len(), 1);
        let b = with_header(4, "{}", &data);
        assert!(parse(p, &b, &mut w)
            .unwrap_err()
            .to_string()
            .contains("version 4"));
    }

    #[test]
    fn encoded_header_is_aligned() {
        for n in [0usize, 7, 123456789] {
            let h = header_bytes("<f8", n);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(*h.last().unwrap(), b'\n');
        }
        let b = encode_f64(&[3.5, -1.0]);
        assert_eq!(
            parse(Path::new("y.npy"), &b, &mut Vec::new()).unwrap(),
            vec![3.5, -1.0]
        );
    }
}
