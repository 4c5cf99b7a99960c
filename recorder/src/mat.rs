//! MATLAB Level 5 MAT-files (`.mat`, what `load` and `scipy.io.loadmat` read): double
//! column vectors and char rows, written directly from the published format (MathWorks,
//! "MAT-File Format", Level 5), so no MATLAB runtime or C library is needed.
use std::io::Write;

const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_UTF8: u32 = 16;
const MX_CHAR: u32 = 4;
const MX_DOUBLE: u32 = 6;

/// One variable of a MAT-file.
pub enum MatValue<'a> {
    /// An n×1 double column.
    Column(&'a [f64]),
    /// A 1×n char row, stored as UTF-8 (which MATLAB and scipy decode; n counts
    /// characters).
    Text(&'a str),
}

/// A name MATLAB accepts: a letter, then letters, digits and `_`, at most 63 long.
pub fn valid_name(name: &str) -> bool {
    let mut b = name.bytes();
    b.next().is_some_and(|c| c.is_ascii_alphabetic())
        && b.all(|c| c.is_ascii_alphanumeric() || c == b'_')
        && name.len() <= 63
}

fn element(out: &mut Vec<u8>, ty: u32, data: &[u8]) {
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    // Every element ends on an 8-byte boundary.
    out.resize(out.len().next_multiple_of(8), 0);
}

fn matrix(name: &str, value: &MatValue<'_>) -> Vec<u8> {
    let mut body = Vec::new();
    let (class, rows, cols) = match value {
        MatValue::Column(v) => (MX_DOUBLE, v.len(), 1),
        MatValue::Text(t) => (MX_CHAR, 1, t.chars().count()),
    };
    let flags = [class.to_le_bytes(), 0u32.to_le_bytes()].concat();
    element(&mut body, MI_UINT32, &flags);
    let dims = [(rows as i32).to_le_bytes(), (cols as i32).to_le_bytes()].concat();
    element(&mut body, MI_INT32, &dims);
    element(&mut body, MI_INT8, name.as_bytes());
    match value {
        MatValue::Column(v) => {
            let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            element(&mut body, MI_DOUBLE, &data);
        }
        MatValue::Text(t) => element(&mut body, MI_UTF8, t.as_bytes()),
    }
    let mut out = Vec::with_capacity(body.len() + 8);
    out.extend_from_slice(&MI_MATRIX.to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
    out
}

/// Writes `vars` (name, value) as a MAT-file; `description` goes into its header text.
/// A name MATLAB would not accept, or a variable beyond 4 GiB, is refused.
pub fn write_mat<W: Write>(
    out: &mut W,
    description: &str,
    vars: &[(&str, MatValue<'_>)],
) -> std::io::Result<()> {
    let mut header = format!("MATLAB 5.0 MAT-file, {description}").into_bytes();
    header.truncate(116);
    header.resize(116, b' ');
    header.extend_from_slice(&[0; 8]);
    header.extend_from_slice(&0x0100u16.to_le_bytes());
    header.extend_from_slice(b"IM");
    out.write_all(&header)?;
    for (name, value) in vars {
        if !valid_name(name) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{name:?} is not a MATLAB variable name"),
            ));
        }
        let bytes = match value {
            MatValue::Column(v) => v.len() * 8,
            MatValue::Text(t) => t.len(),
        };
        if bytes > u32::MAX as usize - 256 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{name}: {bytes} bytes do not fit a Level 5 MAT-file variable"),
            ));
        }
        out.write_all(&matrix(name, value))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_one_column_have_the_published_layout() {
        let mut out = Vec::new();
        write_mat(&mut out, "test", &[("y", MatValue::Column(&[1.0, 2.0]))]).unwrap();
        assert_eq!(out.len() % 8, 0);
        assert_eq!(&out[..19], b"MATLAB 5.0 MAT-file");
        assert_eq!(&out[124..128], &[0x00, 0x01, b'I', b'M']);
        let tag = u32::from_le_bytes(out[128..132].try_into().unwrap());
        let size = u32::from_le_bytes(out[132..136].try_into().unwrap()) as usize;
        assert_eq!((tag, 128 + 8 + size), (MI_MATRIX, out.len()));
        assert!(write_mat(&mut Vec::new(), "t", &[("1x", MatValue::Text("a"))]).is_err());
        assert!(valid_name("wake_latency") && !valid_name("t-s"));
    }
}
