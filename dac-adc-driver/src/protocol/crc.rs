//! CRC-16/CCITT-FALSE: width 16, poly 0x1021, init 0xFFFF, not reflected, xorout 0x0000,
//! check value 0x29B1 over the ASCII bytes `123456789`. Chosen because every
//! microcontroller vendor ships it (STM32 CRC unit, AVR `_crc_ccitt_update` with the
//! non-reflected variant, Zephyr `crc16_itu_t`), so the firmware side costs nothing.

/// The CRC of `123456789`, for checking an implementation.
pub const CRC16_CHECK: u16 = 0x29B1;

const fn table() -> [u16; 256] {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = (i as u16) << 8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x8000 != 0 {
                (c << 1) ^ 0x1021
            } else {
                c << 1
            };
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static TABLE: [u16; 256] = table();

/// CRC-16/CCITT-FALSE of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in data {
        crc = (crc << 8) ^ TABLE[((crc >> 8) as u8 ^ b) as usize];
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_of_the_catalogue() {
        assert_eq!(crc16(b"123456789"), CRC16_CHECK);
        assert_eq!(crc16(b""), 0xFFFF);
    }

    #[test]
    fn table_matches_the_bitwise_definition() {
        let bitwise = |data: &[u8]| {
            let mut crc = 0xFFFFu16;
            for &b in data {
                crc ^= (b as u16) << 8;
                for _ in 0..8 {
                    crc = if crc & 0x8000 != 0 {
                        (crc << 1) ^ 0x1021
                    } else {
                        crc << 1
                    };
                }
            }
            crc
        };
        let data: Vec<u8> = (0..=255u8).collect();
        assert_eq!(crc16(&data), bitwise(&data));
    }
}
