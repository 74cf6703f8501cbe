//! CRC-32 of IEEE 802.3, the 802.11 frame check sequence (IEEE 802.11-2016 9.2.4.8).
//!
//! Generator polynomial x^32 + x^26 + x^23 + x^22 + x^16 + x^12 + x^11 + x^10 + x^8 + x^7 +
//! x^5 + x^4 + x^2 + x + 1 (0x04C11DB7), processed least significant bit first (the reflected
//! form 0xEDB88320), register initialised to all ones, result complemented ("CRC-32/ISO-HDLC";
//! check value `crc32(b"123456789") == 0xCBF43926`). The FCS field carries the result
//! little-endian, which is the bit order IEEE 802.11-2016 9.2.4.8 transmits.
//!
//! ```
//! use kairos::net::pcap::crc32::crc32;
//! assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
//! ```

/// The reflected polynomial.
pub const POLY_REFLECTED: u32 = 0xEDB8_8320;

/// CRC-32 (IEEE 802.3) of `data`, by `crc32fast` (PCLMULQDQ folding where the CPU has it, a
/// slice-by-16 table otherwise; the tests below check it against the bit-serial definition).
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-at-a-time reference, straight from the definition.
    fn crc32_bitwise(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in data {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    POLY_REFLECTED ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    #[test]
    fn standard_check_values() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

    #[test]
    fn table_matches_bitwise_definition() {
        let data: Vec<u8> = (0..=255u8).chain((0..100).map(|i| i * 7)).collect();
        for n in [0, 1, 5, 64, data.len()] {
            assert_eq!(crc32(&data[..n]), crc32_bitwise(&data[..n]));
        }
    }

    #[test]
    fn residue_of_message_plus_fcs_is_the_magic_constant() {
        // Appending the FCS little-endian gives the CRC-32 residue 0x2144DF1C (complemented
        // form of the "magic number" 0xDEBB20E3), which is how receivers check frames.
        let mut m = b"kairos frame".to_vec();
        let fcs = crc32(&m);
        m.extend_from_slice(&fcs.to_le_bytes());
        assert_eq!(crc32(&m), 0x2144_DF1C);
    }
}
