//! Fuzzes `tokenizer::detokenize`: any token sequence decodes or fails with a typed error, and a
//! decoded mesh survives a tokenize/detokenize round trip unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshpad_mesh::tokenizer::{detokenize, run_ids, tokenize};

fuzz_target!(|data: &[u8]| {
    // Two bytes per token, so ids beyond the vocabulary are exercised too; the top bits are
    // mostly masked so valid-looking sequences stay common.
    let tokens: Vec<u16> = data
        .chunks_exact(2)
        .map(|c| {
            let t = u16::from_le_bytes([c[0], c[1]]);
            if t & 0x8000 != 0 { t } else { t % 132 }
        })
        .collect();
    let _ = run_ids(&tokens);
    if let Ok(q) = detokenize(&tokens) {
        let again = detokenize(&tokenize(&q).tokens).expect("tokens of a decoded mesh decode");
        assert_eq!(again, q);
    }
});
