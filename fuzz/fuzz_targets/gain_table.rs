//! The gain-table codec on arbitrary bytes: `decode` refuses or returns a validated table whose
//! accessors index within bounds, which encodes and decodes back to itself.

#![no_main]

use gain_table as table;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The bytes as they are (the container's checks), and the bytes after the header as a
    // payload under a correct header, so that mutations reach bincode and the validation
    // instead of stopping at the checksum.
    check(data);
    if let Some(payload) = data.get(table::HEADER_BYTES..) {
        let mut bytes = Vec::with_capacity(data.len());
        bytes.extend_from_slice(&table::MAGIC);
        bytes.extend_from_slice(&table::FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        bytes.extend_from_slice(payload);
        check(&bytes);
    }
});

fn check(data: &[u8]) {
    let Ok(t) = table::decode(data) else {
        return;
    };
    t.validate().expect("a decoded table validates");
    let h = &t.header;
    let (n, m, p) = (
        h.n_states as usize,
        h.n_inputs as usize,
        h.n_outputs as usize,
    );
    for period in &t.periods {
        let last = period.horizon as usize - 1;
        for k in [0, last] {
            assert_eq!(period.gain_at(k, n, m).len(), m * n);
            assert_eq!(period.u_ff_at(k, m).len(), m);
            assert_eq!(period.x_ref_at(k, n).len(), n);
            if let Some(e) = &period.estimator {
                assert_eq!(e.phi_minus_hc_at(k, n).len(), n * n);
                assert_eq!(e.h_at(k, n, p).len(), n * p);
                assert_eq!(e.gamma_at(k, n, m).len(), n * m);
                assert_eq!(e.c_at(k, p, n).len(), p * n);
            }
        }
        assert_eq!(period.x_ref_at(last + 1, n).len(), n);
        assert!(period.period_s() > 0.0);
    }
    let periods: Vec<u64> = t.periods.iter().map(|p| p.period_ns).collect();
    t.expect(n, m, &periods, &h.model, &h.design_hash)
        .expect("a table matches its own header");
    assert!(
        t.expect(n + 1, m, &periods, &h.model, &h.design_hash)
            .is_err()
    );
    let _ = table::info(&t).to_string();
    let bytes = table::encode(&t).expect("a decoded table encodes");
    assert_eq!(table::decode(&bytes).expect("re-decodes"), t);
}
