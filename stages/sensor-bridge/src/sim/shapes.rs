//! The solid each placed object is rendered as.

/// Side (m) of the cube that stands for an object of a class the table below does not name.
pub const DEFAULT_OBJECT_SIZE_M: f64 = 0.12;

/// Cube sides (m) by household class name: small cutlery 6 cm, cups and glasses about 8 cm,
/// dishes and pans about 22 cm, furniture-sized anchors 25 cm. Those anchors (table, desk,
/// stove, sofa, sink) sit at half their furniture's height, so their cube is inside the
/// furniture block and is never seen: the furniture itself stands for them.
const SIZES_M: [(&str, f64); 29] = [
    ("table", 0.25),
    ("chair", 0.25),
    ("plate", 0.22),
    ("fork", 0.06),
    ("knife", 0.06),
    ("spoon", 0.06),
    ("bowl", 0.15),
    ("glass", 0.08),
    ("cup", 0.08),
    ("mug", 0.09),
    ("bottle", 0.08),
    ("stove", 0.25),
    ("pan", 0.22),
    ("pot", 0.22),
    ("cutting_board", 0.25),
    ("desk", 0.25),
    ("monitor", 0.25),
    ("keyboard", 0.20),
    ("mouse", 0.06),
    ("laptop", 0.20),
    ("notebook", 0.15),
    ("pen", 0.06),
    ("lamp", 0.20),
    ("sofa", 0.25),
    ("book", 0.12),
    ("sink", 0.25),
    ("sponge", 0.08),
    ("detergent", 0.12),
    ("broom", 0.25),
];

/// Side (m) of the axis-aligned cube an object of class `name` is rendered as.
pub fn object_size_m(name: &str) -> f64 {
    SIZES_M
        .iter()
        .find(|(n, _)| *n == name)
        .map_or(DEFAULT_OBJECT_SIZE_M, |&(_, s)| s)
}
