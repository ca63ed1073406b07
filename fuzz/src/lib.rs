//! What the fuzz targets share: the model targets' run limit and input, and the flag byte
//! that lets a mutated `cat-int8` file (the int8 blob `.cat8` and the float model `.catf`
//! have the same envelope: magic, version, header length, declared length at bytes 8..12,
//! CRC-32 in the last four bytes) get past its length and checksum checks to the
//! structural ones.

/// Splits a fuzz input into its flag byte and the file, and applies the flags: bit 1
/// writes the file's length into its declared-length field (bytes 8..12); bit 0 then
/// recomputes the CRC-32 in the four bytes before the declared end, when the declared
/// length fits the file (else it is left for the envelope checks to reject). `None` for
/// an empty input.
pub fn sealed_file(data: &[u8]) -> Option<(u8, Vec<u8>)> {
    let (&flags, rest) = data.split_first()?;
    let mut file = rest.to_vec();
    if flags & 2 != 0 && file.len() >= 12 {
        let len = file.len() as u32;
        file[8..12].copy_from_slice(&len.to_le_bytes());
    }
    if flags & 1 != 0 && file.len() >= 12 {
        let declared = u32::from_le_bytes([file[8], file[9], file[10], file[11]]) as usize;
        if (12..=file.len()).contains(&declared) {
            let crc = cat_int8::crc32(&file[..declared - 4]);
            file[declared - 4..declared].copy_from_slice(&crc.to_le_bytes());
        }
    }
    Some((flags, file))
}

/// Largest model (multiply-accumulates per frame) the model targets run, to keep an
/// iteration in milliseconds; the seed models take a few thousand. Larger accepted models
/// are checked but not run.
pub const MAX_RUN_MACS: u64 = 2_000_000;

/// The deterministic network input the model targets run on: `len` bytes that depend on
/// the input's flag byte.
pub fn model_input(len: usize, flags: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(37) ^ flags)
        .collect()
}
