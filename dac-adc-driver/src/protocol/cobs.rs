//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999): removes every 0x00 from a
//! frame so 0x00 can delimit frames on the wire. A receiver that loses sync (a dropped or
//! corrupted byte) is back in step at the next 0x00, which is why a serial link without
//! retransmission wants it.

/// Largest encoded size of `n` payload bytes (one code byte per started 254-byte block).
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// Why a COBS block could not be decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CobsError {
    /// A 0x00 inside an encoded frame (only the delimiter may be zero).
    #[error("zero byte at {0} inside a COBS frame")]
    Zero(usize),
    /// A code byte points past the end of the frame.
    #[error("COBS code at {0} runs past the end of the frame")]
    Overrun(usize),
    /// The output buffer is too small.
    #[error("decoded frame longer than {0} bytes")]
    TooLong(usize),
}

/// Encodes `src` into `dst` (without the trailing delimiter); returns the encoded length.
/// `dst` must hold [`max_encoded_len`]`(src.len())` bytes.
pub fn encode(src: &[u8], dst: &mut [u8]) -> usize {
    let mut code_at = 0;
    let mut out = 1;
    let mut code = 1u8;
    for &b in src {
        if b == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                dst[code_at] = code;
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    out
}

/// Decodes one frame `src` (delimiter removed) into `dst`; returns the decoded length.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, CobsError> {
    let cap = dst.len();
    let mut i = 0;
    let mut out = 0;
    while i < src.len() {
        let code = src[i];
        if code == 0 {
            return Err(CobsError::Zero(i));
        }
        let end = i + code as usize;
        if end > src.len() {
            return Err(CobsError::Overrun(i));
        }
        for (j, &b) in src[i + 1..end].iter().enumerate() {
            if b == 0 {
                return Err(CobsError::Zero(i + 1 + j));
            }
            *dst.get_mut(out).ok_or(CobsError::TooLong(cap))? = b;
            out += 1;
        }
        i = end;
        // A full block (0xFF) carries no implied zero; the last block neither.
        if code != 0xFF && i < src.len() {
            *dst.get_mut(out).ok_or(CobsError::TooLong(cap))? = 0;
            out += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(src: &[u8]) -> Vec<u8> {
        let mut d = vec![0; max_encoded_len(src.len())];
        let n = encode(src, &mut d);
        d.truncate(n);
        d
    }

    #[test]
    fn examples_of_the_paper_and_wikipedia() {
        assert_eq!(enc(&[0x00]), [0x01, 0x01]);
        assert_eq!(enc(&[0x00, 0x00]), [0x01, 0x01, 0x01]);
        assert_eq!(
            enc(&[0x11, 0x22, 0x00, 0x33]),
            [0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            enc(&[0x11, 0x00, 0x00, 0x00]),
            [0x02, 0x11, 0x01, 0x01, 0x01]
        );
        let ramp: Vec<u8> = (1..=254).collect();
        let e = enc(&ramp);
        assert_eq!(e[0], 0xFF);
        assert_eq!(e.len(), 256);
        assert_eq!(e[255], 0x01);
    }

    #[test]
    fn round_trip_of_edge_lengths() {
        for n in [0usize, 1, 253, 254, 255, 508, 600] {
            for fill in [0u8, 1, 0xAA] {
                let src: Vec<u8> = (0..n).map(|i| if i % 7 == 3 { fill } else { 9 }).collect();
                let e = enc(&src);
                assert!(!e.contains(&0));
                let mut d = vec![0; n + 1];
                let m = decode(&e, &mut d).unwrap();
                assert_eq!(&d[..m], &src[..], "n = {n}");
            }
        }
    }
}
