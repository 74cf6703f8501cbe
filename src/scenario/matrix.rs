//! Matrices in scenarios: a scalar (times the identity), a diagonal list, or a full matrix
//! (list of rows).
//!
//! ```
//! use kairos::scenario::MatrixSpec;
//! let m: MatrixSpec = toml::from_str::<toml::Table>("p = 0.5").unwrap()["p"].clone().try_into().unwrap();
//! assert_eq!(m.to_matrix(2).unwrap()[(1, 1)], 0.5);
//! ```

use nalgebra::{DMatrix, DVector};
use std::fmt;

/// Why a [`MatrixSpec`] does not give the matrix asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MatrixError {
    /// A diagonal list of the wrong length.
    #[error("diagonal has {got} entries, expected {n}")]
    DiagonalLength {
        /// The entries given.
        got: usize,
        /// The size asked for.
        n: usize,
    },
    /// A list of rows that is not n x n.
    #[error("expected {n} rows of {n} numbers")]
    Shape {
        /// The size asked for.
        n: usize,
    },
    /// A full matrix with a non-zero off-diagonal entry where a diagonal one is needed.
    #[error("must be diagonal")]
    NotDiagonal,
}

/// A square matrix as written in a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum MatrixSpec {
    /// `p = 0.5` means 0.5 I.
    Scalar(f64),
    /// `p = [0.5, 0.5, 1.0]` means diag(0.5, 0.5, 1.0).
    Diagonal(Vec<f64>),
    /// `p = [[1, 0], [0, 2]]`, row by row.
    Full(Vec<Vec<f64>>),
}

impl MatrixSpec {
    /// The n x n matrix, or a message saying why the shape does not fit.
    pub fn to_matrix(&self, n: usize) -> Result<DMatrix<f64>, MatrixError> {
        match self {
            MatrixSpec::Scalar(s) => Ok(DMatrix::identity(n, n) * *s),
            MatrixSpec::Diagonal(d) => {
                if d.len() != n {
                    return Err(MatrixError::DiagonalLength { got: d.len(), n });
                }
                Ok(DMatrix::from_diagonal(&DVector::from_column_slice(d)))
            }
            MatrixSpec::Full(rows) => {
                if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                    return Err(MatrixError::Shape { n });
                }
                Ok(DMatrix::from_fn(n, n, |i, j| rows[i][j]))
            }
        }
    }

    /// The diagonal, if the matrix is diagonal (scalar or list, or a full matrix with zero
    /// off-diagonal entries).
    pub fn diagonal(&self, n: usize) -> Result<DVector<f64>, MatrixError> {
        let m = self.to_matrix(n)?;
        for i in 0..n {
            for j in 0..n {
                if i != j && m[(i, j)] != 0.0 {
                    return Err(MatrixError::NotDiagonal);
                }
            }
        }
        Ok(m.diagonal())
    }

    /// `true` if the (symmetric part of the) matrix is positive definite.
    pub fn is_positive_definite(&self, n: usize) -> bool {
        match self.to_matrix(n) {
            Ok(m) => {
                let sym = (&m + m.transpose()) * 0.5;
                (&sym - &m).amax() <= 1e-12 * m.amax().max(1.0) && sym.cholesky().is_some()
            }
            Err(_) => false,
        }
    }
}

/// A number, a list of numbers (the diagonal) or a list of rows, as [`MatrixSpec`] reads them.
impl schemars::JsonSchema for MatrixSpec {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Matrix".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "A square matrix: a number s (s times the identity), a list (the diagonal) or a list of rows (the full matrix).",
            "anyOf": [
                { "type": "number" },
                { "type": "array", "items": { "type": "number" }, "minItems": 1 },
                { "type": "array", "items": { "type": "array", "items": { "type": "number" } }, "minItems": 1 }
            ],
            "examples": [0.5, [0.5, 0.5, 1.0], [[1.0, 0.0], [0.0, 2.0]]]
        })
    }
}

impl serde::Serialize for MatrixSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            MatrixSpec::Scalar(x) => s.serialize_f64(*x),
            MatrixSpec::Diagonal(d) => d.serialize(s),
            MatrixSpec::Full(r) => r.serialize(s),
        }
    }
}

impl<'de> serde::Deserialize<'de> for MatrixSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = MatrixSpec;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(
                    f,
                    "a number (times the identity), a list (the diagonal) or a list of rows"
                )
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<MatrixSpec, E> {
                Ok(MatrixSpec::Scalar(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<MatrixSpec, A::Error> {
                #[derive(serde::Deserialize)]
                #[serde(untagged)]
                enum Item {
                    Num(f64),
                    Row(Vec<f64>),
                }
                let mut nums = Vec::new();
                let mut rows = Vec::new();
                while let Some(item) = seq.next_element::<Item>()? {
                    match item {
                        Item::Num(x) => nums.push(x),
                        Item::Row(r) => rows.push(r),
                    }
                }
                match (nums.is_empty(), rows.is_empty()) {
                    (false, true) => Ok(MatrixSpec::Diagonal(nums)),
                    (true, false) => Ok(MatrixSpec::Full(rows)),
                    (true, true) => Err(serde::de::Error::custom("empty matrix")),
                    (false, false) => Err(serde::de::Error::custom(
                        "mixes numbers and rows: write a diagonal list or a list of rows",
                    )),
                }
            }
        }
        d.deserialize_any(V)
    }
}
