//! Device copies of constant rows (bin edges, atom indices, discount powers, bin centres),
//! made once per device and contents. An update then copies nothing from the host but its
//! inputs: a captured update graph cannot record a host copy (see [`crate::capture`]), and
//! on a GPU each copy is a synchronising transfer.

use burn::tensor::{Device, Tensor, TensorData};
use std::cell::RefCell;

/// Distinct rows kept per thread (a run uses a handful; tests build many supports).
const CAPACITY: usize = 256;

struct Entry {
    device: Device,
    bits: Vec<u32>,
    row: Tensor<2>,
}

thread_local! {
    static ROWS: RefCell<Vec<Entry>> = const { RefCell::new(Vec::new()) };
}

/// The `[1, n]` f32 tensor of `values` on `device`, from the cache when it was made before.
pub fn row(values: impl Iterator<Item = f64>, device: &Device) -> Tensor<2> {
    let values: Vec<f32> = values.map(|v| v as f32).collect();
    let bits: Vec<u32> = values.iter().map(|v| v.to_bits()).collect();
    ROWS.with_borrow_mut(|rows| {
        if let Some(e) = rows.iter().find(|e| e.bits == bits && &e.device == device) {
            return e.row.clone();
        }
        let n = values.len();
        let row = Tensor::<2>::from_data(TensorData::new(values, [1, n]), device);
        if rows.len() == CAPACITY {
            rows.remove(0);
        }
        rows.push(Entry {
            device: device.clone(),
            bits,
            row: row.clone(),
        });
        row
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_is_made_once_and_holds_its_values() {
        let dev = Device::flex();
        let values = [0.5, -1.25, 3.0];
        let a = row(values.iter().copied(), &dev);
        let b = row(values.iter().copied(), &dev);
        let c = row([0.5, -1.25, 3.5].into_iter(), &dev);
        let read = |t: Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(read(a), vec![0.5, -1.25, 3.0]);
        assert_eq!(read(b), vec![0.5, -1.25, 3.0]);
        assert_eq!(read(c), vec![0.5, -1.25, 3.5]);
        let cached = ROWS.with_borrow(|rows| rows.iter().filter(|e| e.bits.len() == 3).count());
        assert_eq!(cached, 2, "the repeated row is served from the cache");
    }
}
