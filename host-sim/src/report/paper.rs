//! The paper's published Tables I and II (Clement & Kelly, "How to Train a CAT", RA-L 2018),
//! as facts to print beside this project's figures. They were measured on the paper's data
//! (ETHL, Virtual KITTI, KITTI) with its reference implementation, not on this project's
//! data: a report shows them side by side, labelled as the paper's, never as a comparison
//! on equal terms.
//!
//! The paper's tables use the figures of [`crate::eval::PaperMetrics`]: frames tracked
//! before the first loss, and mean pose errors over those frames per metre of their path.

/// One row of the paper's Table I (VO) or Table II (relocalization).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// The paper's sequence name (`ETHL/syn1`, `VKITTI/0001`, `KITTI/05`, ...).
    pub sequence: &'static str,
    /// The condition, in this project's names (`static`, `local`, `global`,
    /// `local_global`, `flashlight`; `overcast`, `clone`, `morning`, `sunset`; `light`,
    /// `dark`).
    pub condition: &'static str,
    /// Frames tracked (%) without and with the CAT, average translational error (% of
    /// distance) without and with, average rotational error (1e-2 deg/m) without and with.
    pub values: [f64; 6],
}

/// A row (for the tables below).
const fn row(sequence: &'static str, condition: &'static str, values: [f64; 6]) -> PaperRow {
    PaperRow {
        sequence,
        condition,
        values,
    }
}

impl PaperRow {
    /// Frames tracked (%): without CAT, with CAT.
    pub fn tracked_percent(&self) -> (f64, f64) {
        (self.values[0], self.values[1])
    }

    /// Average translational error (% of distance): without CAT, with CAT.
    pub fn trans_err_percent(&self) -> (f64, f64) {
        (self.values[2], self.values[3])
    }

    /// Average rotational error (deg/m, not the table's 1e-2 deg/m): without, with CAT.
    pub fn rot_err_deg_per_m(&self) -> (f64, f64) {
        (self.values[4] / 100.0, self.values[5] / 100.0)
    }
}

/// Table I of the paper: direct VO on the ETHL sequences, without and with the CAT.
pub const TABLE_I: &[PaperRow] = &[
    row(
        "ETHL/syn1",
        "static",
        [100.00, 100.00, 1.44, 1.55, 44.73, 45.17],
    ),
    row(
        "ETHL/syn1",
        "local",
        [100.00, 100.00, 3.22, 1.78, 115.21, 45.06],
    ),
    row(
        "ETHL/syn1",
        "global",
        [100.00, 100.00, 4.88, 1.55, 227.86, 49.28],
    ),
    row(
        "ETHL/syn1",
        "local_global",
        [100.00, 100.00, 4.44, 1.78, 135.29, 61.71],
    ),
    row(
        "ETHL/syn1",
        "flashlight",
        [100.00, 100.00, 36.85, 7.88, 1092.67, 178.25],
    ),
    row(
        "ETHL/syn2",
        "static",
        [100.00, 100.00, 1.66, 1.66, 32.35, 31.07],
    ),
    row(
        "ETHL/syn2",
        "local",
        [100.00, 100.00, 4.22, 1.66, 111.00, 32.74],
    ),
    row(
        "ETHL/syn2",
        "global",
        [100.00, 100.00, 7.93, 1.66, 165.35, 30.95],
    ),
    row(
        "ETHL/syn2",
        "local_global",
        [100.00, 100.00, 7.42, 1.66, 139.00, 31.84],
    ),
    row(
        "ETHL/syn2",
        "flashlight",
        [100.00, 100.00, 23.66, 6.91, 1293.22, 98.85],
    ),
    row(
        "ETHL/real",
        "local",
        [100.00, 100.00, 2.30, 1.51, 102.30, 87.79],
    ),
    row(
        "ETHL/real",
        "global",
        [100.00, 100.00, 3.62, 3.48, 125.75, 121.76],
    ),
    row(
        "ETHL/real",
        "flashlight",
        [100.00, 100.00, 3.39, 2.81, 185.63, 182.82],
    ),
];

/// Table II of the paper: relocalization against a map made in the canonical condition
/// (ETHL `static`, Virtual KITTI `overcast`, KITTI `clone`), without and with the CAT.
pub const TABLE_II: &[PaperRow] = &[
    row(
        "ETHL/syn1",
        "static",
        [100.00, 100.00, 1.44, 1.55, 45.17, 44.73],
    ),
    row(
        "ETHL/syn1",
        "local",
        [98.98, 100.00, 1.67, 1.55, 48.22, 45.28],
    ),
    row(
        "ETHL/syn1",
        "global",
        [5.91, 100.00, 41.94, 1.55, 1151.61, 45.17],
    ),
    row(
        "ETHL/syn1",
        "local_global",
        [8.07, 100.00, 74.55, 1.55, 794.55, 45.50],
    ),
    row(
        "ETHL/syn1",
        "flashlight",
        [1.59, 31.02, 833.33, 6.10, 38100.00, 97.87],
    ),
    row(
        "ETHL/syn2",
        "static",
        [100.00, 100.00, 1.66, 1.66, 32.35, 31.07],
    ),
    row(
        "ETHL/syn2",
        "local",
        [97.02, 100.00, 1.58, 1.53, 33.25, 36.96],
    ),
    row(
        "ETHL/syn2",
        "global",
        [4.84, 100.00, 206.25, 1.53, 3293.75, 37.08],
    ),
    row(
        "ETHL/syn2",
        "local_global",
        [5.00, 100.00, 223.53, 1.53, 3905.88, 36.96],
    ),
    row(
        "ETHL/syn2",
        "flashlight",
        [1.94, 40.08, 887.50, 2.51, 38362.50, 55.91],
    ),
    row(
        "VKITTI/0001",
        "overcast",
        [100.00, 100.00, 1.74, 1.46, 1.21, 0.69],
    ),
    row(
        "VKITTI/0001",
        "clone",
        [40.72, 100.00, 1.38, 1.46, 1.53, 0.69],
    ),
    row(
        "VKITTI/0001",
        "morning",
        [41.83, 50.56, 1.21, 1.13, 1.35, 1.06],
    ),
    row(
        "VKITTI/0001",
        "sunset",
        [6.71, 45.86, 56.92, 1.04, 52.22, 0.91],
    ),
    row(
        "VKITTI/0002",
        "overcast",
        [100.00, 100.00, 11.07, 0.92, 4.65, 0.97],
    ),
    row(
        "VKITTI/0002",
        "clone",
        [13.73, 100.00, 43.40, 0.92, 32.30, 0.94],
    ),
    row(
        "VKITTI/0002",
        "morning",
        [46.78, 100.00, 25.96, 0.93, 11.48, 1.01],
    ),
    row(
        "VKITTI/0002",
        "sunset",
        [80.26, 81.97, 6.58, 0.85, 3.11, 0.98],
    ),
    row(
        "VKITTI/0006",
        "overcast",
        [100.00, 100.00, 0.69, 0.42, 0.44, 0.29],
    ),
    row(
        "VKITTI/0006",
        "clone",
        [1.48, 94.44, 6900.00, 1.55, 67800.00, 1.16],
    ),
    row(
        "VKITTI/0006",
        "morning",
        [84.07, 93.70, 2.41, 1.52, 6.48, 1.91],
    ),
    row(
        "VKITTI/0006",
        "sunset",
        [82.59, 88.52, 3.32, 1.99, 2.36, 2.52],
    ),
    row(
        "VKITTI/0018",
        "overcast",
        [100.00, 100.00, 9.39, 10.10, 4.67, 4.99],
    ),
    row(
        "VKITTI/0018",
        "clone",
        [0.59, 100.00, 318.34, 10.19, 1311.83, 5.08],
    ),
    row(
        "VKITTI/0018",
        "morning",
        [3.54, 67.85, 90.88, 6.32, 68.16, 3.05],
    ),
    row(
        "VKITTI/0018",
        "sunset",
        [10.03, 100.00, 11.04, 5.29, 21.98, 3.54],
    ),
    row(
        "VKITTI/0020",
        "overcast",
        [100.00, 100.00, 8.25, 7.87, 1.91, 0.90],
    ),
    row(
        "VKITTI/0020",
        "clone",
        [4.54, 9.20, 189.17, 12.75, 22.83, 7.93],
    ),
    row(
        "VKITTI/0020",
        "morning",
        [19.47, 23.89, 22.25, 22.50, 2.77, 2.71],
    ),
    row(
        "VKITTI/0020",
        "sunset",
        [9.44, 24.61, 24.81, 22.87, 11.54, 2.64],
    ),
    row(
        "KITTI/05",
        "clone",
        [100.00, 100.00, 1.99, 1.65, 0.38, 0.80],
    ),
    row("KITTI/05", "light", [2.32, 18.10, 86.45, 2.88, 23.92, 1.70]),
    row("KITTI/05", "dark", [2.50, 5.32, 12.94, 1.72, 9.40, 5.08]),
];

/// The rows of `table` for `sequence` (for example `ETHL/syn1`), in the paper's order.
pub fn rows<'a>(
    table: &'a [PaperRow],
    sequence: &'a str,
) -> impl Iterator<Item = &'a PaperRow> + 'a {
    table.iter().filter(move |r| r.sequence == sequence)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_hold_the_headline_rows() {
        // The headline figures: ETHL/syn1 VO under global with the
        // CAT, 1.55 % and 0.49 deg/m (4.88 % and 2.28 deg/m without); relocalization under
        // global 100 % with, 5.91 % without; VKITTI/0001 sunset 45.86 % with, 6.71 % without.
        let vo = rows(TABLE_I, "ETHL/syn1")
            .find(|r| r.condition == "global")
            .unwrap();
        assert_eq!(vo.trans_err_percent(), (4.88, 1.55));
        let (without, with) = vo.rot_err_deg_per_m();
        assert!((without - 2.2786).abs() < 1e-12 && (with - 0.4928).abs() < 1e-12);
        let reloc = rows(TABLE_II, "ETHL/syn1")
            .find(|r| r.condition == "global")
            .unwrap();
        assert_eq!(reloc.tracked_percent(), (5.91, 100.0));
        let sunset = rows(TABLE_II, "VKITTI/0001")
            .find(|r| r.condition == "sunset")
            .unwrap();
        assert_eq!(sunset.tracked_percent(), (6.71, 45.86));
        assert_eq!(rows(TABLE_I, "ETHL/syn1").count(), 5);
        assert_eq!(rows(TABLE_II, "KITTI/05").count(), 3);
        assert_eq!((TABLE_I.len(), TABLE_II.len()), (13, 33));
    }
}
