//! The 64-bit checksum the project uses for content it must recognise across
//! processes: the prior's weights (`policy::gaussian::weights_checksum`) and the
//! compiled scene (`mujoco::Model::content_hash`).

/// 64-bit FNV-1a over bytes.
#[derive(Debug, Clone, Copy)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    /// Continues a hash from an earlier [`Fnv1a::finish`].
    pub fn resume(state: u64) -> Self {
        Self(state)
    }
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    pub fn update_f32s(&mut self, values: &[f32]) {
        for v in values {
            self.update(&v.to_le_bytes());
        }
    }
    pub fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_fnv1a_reference_values() {
        // FNV-1a reference values: "" and "a".
        assert_eq!(Fnv1a::default().finish(), 0xcbf29ce484222325);
        let mut h = Fnv1a::default();
        h.update(b"a");
        assert_eq!(h.finish(), 0xaf63dc4c8601ec8c);
    }
}
