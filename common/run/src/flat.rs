//! A policy's parameters as one flat `f32` vector, the payload of a weights
//! sample: every tensor of the [`ParamStore`] in id order, row-major.

use mastavn_nn::ParamStore;

/// Floats of the flat vector.
pub fn flat_len(store: &ParamStore) -> usize {
    store.numel()
}

/// Writes every parameter into `out` (length [`flat_len`]).
pub fn write_flat(store: &ParamStore, out: &mut [f32]) {
    assert_eq!(out.len(), flat_len(store), "flat parameter length");
    let mut at = 0;
    for id in store.ids() {
        let v = store.value(id).data();
        out[at..at + v.len()].copy_from_slice(v);
        at += v.len();
    }
}

/// Overwrites every parameter from `flat` (length [`flat_len`]).
pub fn read_flat(store: &mut ParamStore, flat: &[f32]) {
    assert_eq!(flat.len(), flat_len(store), "flat parameter length");
    let ids: Vec<_> = store.ids().collect();
    let mut at = 0;
    for id in ids {
        let v = store.value_mut(id).data_mut();
        v.copy_from_slice(&flat[at..at + v.len()]);
        at += v.len();
    }
}

/// FNV-1a over the parameters' bits: equal for bit-identical weights (what
/// the reproducibility checks compare).
pub fn weights_hash(store: &ParamStore) -> u64 {
    let mut h = mastavn_mix::Fnv1a::new();
    for id in store.ids() {
        for v in store.value(id).data() {
            h.write(&v.to_bits().to_le_bytes());
        }
    }
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_nn::Tensor;

    #[test]
    fn flat_round_trip_and_hash() {
        let mut a = ParamStore::new();
        a.insert("w", Tensor::from_vec(&[2, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap()).unwrap();
        a.insert("b", Tensor::from_vec(&[3], vec![-1.0, 0.5, 9.0]).unwrap()).unwrap();
        let mut flat = vec![0.0; flat_len(&a)];
        write_flat(&a, &mut flat);
        assert_eq!(flat, [1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 9.0]);
        let mut b = ParamStore::new();
        b.insert("w", Tensor::zeros(&[2, 2]).unwrap()).unwrap();
        b.insert("b", Tensor::zeros(&[3]).unwrap()).unwrap();
        assert_ne!(weights_hash(&a), weights_hash(&b));
        read_flat(&mut b, &flat);
        assert_eq!(weights_hash(&a), weights_hash(&b));
        assert_eq!(b.value(b.id("b").unwrap()).data(), &[-1.0, 0.5, 9.0]);
    }
}
