//! The dVRK's own kinematic configuration files (JSON with C-style comments), read into typed
//! DH chains. The project's copies live in `assets/kinematics/dvrk/`.
//!
//! Every error names the file and the field, e.g. `PSM.json: DH.joints[2].type: expected
//! "revolute" or "prismatic", got "hinge"`.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde_json::Value;
use srt_core::assets::{AssetRootError, asset_path};
use srt_core::frames::Pose;
use thiserror::Error;

use crate::kinematics::{DhChain, DhLink, JointType};

/// A kinematic file that could not be read or understood.
#[derive(Debug, Error)]
pub enum DataError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        reason: String,
    },
    /// The file is not JSON (after comments are removed).
    #[error("{file}: not valid JSON (comments removed): {reason}")]
    Json {
        /// The file.
        file: PathBuf,
        /// The parser's message, with line and column.
        reason: String,
    },
    /// A field is missing or has the wrong type or value.
    #[error("{file}: {field}: {reason}")]
    Field {
        /// The file.
        file: PathBuf,
        /// JSON path of the field, e.g. `DH.joints[2].offset`.
        field: String,
        /// What was expected.
        reason: String,
    },
    /// The project's asset directory (holding the default files) was not found.
    #[error(transparent)]
    Assets(#[from] AssetRootError),
}

/// Removes `//` and `/* */` comments outside string literals, keeping line breaks so that
/// parser line numbers still match the file.
pub fn strip_json_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    let mut in_string = false;
    while let Some(c) = chars.next() {
        if in_string {
            out.push(c);
            match c {
                '\\' => {
                    if let Some(escaped) = chars.next() {
                        out.push(escaped);
                    }
                }
                '"' => in_string = false,
                _ => {}
            }
            continue;
        }
        match (c, chars.peek()) {
            ('"', _) => {
                in_string = true;
                out.push(c);
            }
            ('/', Some('/')) => {
                for skipped in chars.by_ref() {
                    if skipped == '\n' {
                        out.push('\n');
                        break;
                    }
                }
            }
            ('/', Some('*')) => {
                chars.next();
                let mut previous = ' ';
                for skipped in chars.by_ref() {
                    if skipped == '\n' {
                        out.push('\n');
                    }
                    if previous == '*' && skipped == '/' {
                        break;
                    }
                    previous = skipped;
                }
            }
            _ => out.push(c),
        }
    }
    out
}

/// A parsed kinematic file with field access that reports the file and path on error.
struct Doc {
    file: PathBuf,
    root: Value,
}

impl Doc {
    fn read(path: &Path) -> Result<Doc, DataError> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::Io {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Doc::parse(path, &text)
    }

    fn parse(path: &Path, text: &str) -> Result<Doc, DataError> {
        let root =
            serde_json::from_str(&strip_json_comments(text)).map_err(|e| DataError::Json {
                file: path.to_path_buf(),
                reason: e.to_string(),
            })?;
        Ok(Doc {
            file: path.to_path_buf(),
            root,
        })
    }

    fn err(&self, field: &str, reason: impl Into<String>) -> DataError {
        DataError::Field {
            file: self.file.clone(),
            field: field.to_owned(),
            reason: reason.into(),
        }
    }

    fn get<'a>(&self, value: &'a Value, key: &str, path: &str) -> Result<&'a Value, DataError> {
        value
            .get(key)
            .ok_or_else(|| self.err(&join(path, key), "missing"))
    }

    fn number(&self, value: &Value, key: &str, path: &str) -> Result<f64, DataError> {
        let field = join(path, key);
        let v = self.get(value, key, path)?;
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(&field, format!("expected a number, got {v}")))?;
        if !x.is_finite() {
            return Err(self.err(&field, "not finite"));
        }
        Ok(x)
    }

    fn array<'a>(
        &self,
        value: &'a Value,
        key: &str,
        path: &str,
    ) -> Result<&'a Vec<Value>, DataError> {
        let v = self.get(value, key, path)?;
        v.as_array()
            .ok_or_else(|| self.err(&join(path, key), format!("expected an array, got {v}")))
    }

    fn numbers(&self, value: &Value, key: &str, path: &str) -> Result<Vec<f64>, DataError> {
        let field = join(path, key);
        self.array(value, key, path)?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| self.err(&format!("{field}[{i}]"), "expected a finite number"))
            })
            .collect()
    }

    fn matrix<const R: usize, const C: usize>(
        &self,
        value: &Value,
        key: &str,
        path: &str,
    ) -> Result<[[f64; C]; R], DataError> {
        let field = join(path, key);
        let rows = self.array(value, key, path)?;
        if rows.len() != R {
            return Err(self.err(&field, format!("expected {R} rows, got {}", rows.len())));
        }
        let mut m = [[0.0; C]; R];
        for (r, row) in rows.iter().enumerate() {
            let row = row.as_array().filter(|row| row.len() == C).ok_or_else(|| {
                self.err(&format!("{field}[{r}]"), format!("expected {C} numbers"))
            })?;
            for (c, v) in row.iter().enumerate() {
                m[r][c] = v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                    self.err(&format!("{field}[{r}][{c}]"), "expected a finite number")
                })?;
            }
        }
        Ok(m)
    }

    fn rotation(&self, m: Matrix3<f64>, field: &str) -> Result<UnitQuaternion<f64>, DataError> {
        let orthonormality = (m.transpose() * m - Matrix3::identity()).norm();
        if orthonormality > 1e-6 || m.determinant() < 0.0 {
            return Err(self.err(
                field,
                format!(
                    "not a rotation (|RᵀR − I| = {orthonormality:.2e}, det = {:.3})",
                    m.determinant()
                ),
            ));
        }
        Ok(UnitQuaternion::from_rotation_matrix(
            &Rotation3::from_matrix_unchecked(m),
        ))
    }

    /// A `{ "Translation": [3], "Rotation": [[3]x3] }` transform.
    fn transform(&self, value: &Value, key: &str, path: &str) -> Result<Pose, DataError> {
        let field = join(path, key);
        let t = self.get(value, key, path)?;
        let translation = self.numbers(t, "Translation", &field)?;
        if translation.len() != 3 {
            return Err(self.err(&join(&field, "Translation"), "expected 3 numbers"));
        }
        let r = self.matrix::<3, 3>(t, "Rotation", &field)?;
        let rotation =
            self.rotation(Matrix3::from_fn(|i, j| r[i][j]), &join(&field, "Rotation"))?;
        Ok(Pose::from_parts(
            Translation3::new(translation[0], translation[1], translation[2]),
            rotation,
        ))
    }

    /// A 4×4 homogeneous matrix (rigid).
    fn homogeneous(&self, value: &Value, key: &str, path: &str) -> Result<Pose, DataError> {
        let field = join(path, key);
        let m = self.matrix::<4, 4>(value, key, path)?;
        let m = Matrix4::from_fn(|i, j| m[i][j]);
        let bottom_ok = m[(3, 0)].abs() < 1e-12
            && m[(3, 1)].abs() < 1e-12
            && m[(3, 2)].abs() < 1e-12
            && (m[(3, 3)] - 1.0).abs() < 1e-12;
        if !bottom_ok {
            return Err(self.err(&field, "last row must be [0, 0, 0, 1]"));
        }
        let rotation = self.rotation(m.fixed_view::<3, 3>(0, 0).into_owned(), &field)?;
        Ok(Pose::from_parts(
            Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            rotation,
        ))
    }

    fn links(&self, value: &Value, key: &str, path: &str) -> Result<DhChain, DataError> {
        let field = join(path, key);
        let mut links = Vec::new();
        for (i, link) in self.array(value, key, path)?.iter().enumerate() {
            let lp = format!("{field}[{i}]");
            if let Some(convention) = link.get("convention")
                && convention.as_str() != Some("modified")
            {
                return Err(self.err(
                    &join(&lp, "convention"),
                    format!("only \"modified\" DH is supported, got {convention}"),
                ));
            }
            let joint_type = match link.get("type").and_then(Value::as_str) {
                Some("revolute") => JointType::Revolute,
                Some("prismatic") => JointType::Prismatic,
                other => {
                    return Err(self.err(
                        &join(&lp, "type"),
                        format!("expected \"revolute\" or \"prismatic\", got {other:?}"),
                    ));
                }
            };
            let name = link
                .get("name")
                .and_then(Value::as_str)
                .map_or_else(|| format!("joint{}", i + 1), str::to_owned);
            let limits = match (link.get("qmin"), link.get("qmax")) {
                (None, None) => None,
                _ => {
                    let lo = self.number(link, "qmin", &lp)?;
                    let hi = self.number(link, "qmax", &lp)?;
                    if !(lo < hi) {
                        return Err(self.err(&join(&lp, "qmin"), format!("qmin {lo} ≥ qmax {hi}")));
                    }
                    Some((lo, hi))
                }
            };
            links.push(DhLink {
                name,
                alpha_rad: exact_half_pi(self.number(link, "alpha", &lp)?),
                a_m: self.number(link, "A", &lp)?,
                theta_rad: exact_half_pi(self.number(link, "theta", &lp)?),
                d_m: self.number(link, "D", &lp)?,
                offset: match joint_type {
                    JointType::Revolute => exact_half_pi(self.number(link, "offset", &lp)?),
                    JointType::Prismatic => self.number(link, "offset", &lp)?,
                },
                joint_type,
                limits,
            });
        }
        if links.is_empty() {
            return Err(self.err(&field, "no links"));
        }
        Ok(DhChain { links })
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

/// The files write ±π/2 as ±1.5708; the spec says to read those as exactly ±π/2.
#[allow(clippy::approx_constant)] // 1.5708 is the files' spelling, matched on purpose
fn exact_half_pi(x: f64) -> f64 {
    if (x.abs() - 1.5708).abs() < 1e-9 {
        std::f64::consts::FRAC_PI_2.copysign(x)
    } else {
        x
    }
}

/// The PSM with its large needle driver tool.
#[derive(Debug, Clone)]
pub struct PsmData {
    /// Yaw, pitch, insertion (`PSM.json`) then roll, wrist pitch, wrist yaw (`LND.json`).
    pub chain: DhChain,
    /// `tooltip_offset` (`LND.json`): the last wrist frame to the reported tool frame.
    pub wrist_from_tooltip: Pose,
    /// Jaw range, radians.
    pub jaw_limits_rad: (f64, f64),
}

/// The ECM and its straight endoscope.
#[derive(Debug, Clone)]
pub struct EcmData {
    /// Yaw, pitch, insertion, roll.
    pub chain: DhChain,
    /// The endoscope rotation `[[0,1,0],[-1,0,0],[0,0,1]]` (straight scope).
    pub tip_from_scope: Pose,
}

/// One arm's set-up joints.
#[derive(Debug, Clone)]
pub struct SujArmData {
    /// The arm's name in the file (`ECM`, `PSM1`, …).
    pub name: String,
    /// `world_origin_to_SUJ`.
    pub world_from_suj_base: Pose,
    /// The six set-up joints.
    pub chain: DhChain,
    /// `SUJ_tip_to_tool_origin`: the set-up joints' tip to the arm's remote centre of motion.
    pub suj_tip_from_rcm: Pose,
    /// A plausible set-up joint configuration (`simulated_position`).
    pub simulated_position: Vec<f64>,
}

/// Everything the simulator reads from the dVRK's files.
#[derive(Debug, Clone)]
pub struct DvrkData {
    /// PSM + large needle driver (the same for both PSMs).
    pub psm: PsmData,
    /// ECM + straight endoscope.
    pub ecm: EcmData,
    /// Set-up joints of the ECM.
    pub suj_ecm: SujArmData,
    /// Set-up joints of PSM1 and PSM2.
    pub suj_psm: [SujArmData; 2],
}

/// The directory of the project's copy of the dVRK data (`kinematics/dvrk` under the asset
/// root).
pub fn default_data_dir() -> Result<PathBuf, AssetRootError> {
    asset_path("kinematics/dvrk")
}

impl DvrkData {
    /// Loads `PSM.json`, `LND.json`, `ECM.json` and `suj-simulated.json` from `dir`.
    pub fn load(dir: &Path) -> Result<DvrkData, DataError> {
        let psm_doc = Doc::read(&dir.join("PSM.json"))?;
        let lnd_doc = Doc::read(&dir.join("LND.json"))?;
        let ecm_doc = Doc::read(&dir.join("ECM.json"))?;
        let suj_doc = Doc::read(&dir.join("suj-simulated.json"))?;
        Self::from_docs(&psm_doc, &lnd_doc, &ecm_doc, &suj_doc)
    }

    /// Loads the project's copy (`assets/kinematics/dvrk`).
    pub fn load_default() -> Result<DvrkData, DataError> {
        Self::load(&default_data_dir()?)
    }

    /// Parses the four files from text (for tests of malformed input).
    pub fn parse(psm: &str, lnd: &str, ecm: &str, suj: &str) -> Result<DvrkData, DataError> {
        Self::from_docs(
            &Doc::parse(Path::new("PSM.json"), psm)?,
            &Doc::parse(Path::new("LND.json"), lnd)?,
            &Doc::parse(Path::new("ECM.json"), ecm)?,
            &Doc::parse(Path::new("suj-simulated.json"), suj)?,
        )
    }

    fn from_docs(
        psm_doc: &Doc,
        lnd_doc: &Doc,
        ecm_doc: &Doc,
        suj_doc: &Doc,
    ) -> Result<DvrkData, DataError> {
        let dh = psm_doc.get(&psm_doc.root, "DH", "")?;
        let mut chain = psm_doc.links(dh, "joints", "DH")?;
        expect_len(psm_doc, &chain, 3, "DH.joints")?;
        let dh = lnd_doc.get(&lnd_doc.root, "DH", "")?;
        let tool = lnd_doc.links(dh, "joints", "DH")?;
        expect_len(lnd_doc, &tool, 3, "DH.joints")?;
        chain.links.extend(tool.links);
        let jaw = lnd_doc.get(&lnd_doc.root, "jaw", "")?;
        let jaw_limits_rad = (
            lnd_doc.number(jaw, "qmin", "jaw")?,
            lnd_doc.number(jaw, "qmax", "jaw")?,
        );
        let wrist_from_tooltip = lnd_doc.homogeneous(&lnd_doc.root, "tooltip_offset", "")?;

        let dh = ecm_doc.get(&ecm_doc.root, "DH", "")?;
        let ecm_chain = ecm_doc.links(dh, "links", "DH")?;
        expect_len(ecm_doc, &ecm_chain, 4, "DH.links")?;
        let tip_from_scope = Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::new(
                0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ))),
        );

        let arms = suj_doc.array(&suj_doc.root, "arms", "")?;
        let find = |name: &str| -> Result<SujArmData, DataError> {
            let (i, arm) = arms
                .iter()
                .enumerate()
                .find(|(_, a)| a.get("name").and_then(Value::as_str) == Some(name))
                .ok_or_else(|| suj_doc.err("arms", format!("no arm named {name:?}")))?;
            let path = format!("arms[{i}]");
            let dh = suj_doc.get(arm, "DH", &path)?;
            let chain = suj_doc.links(dh, "links", &join(&path, "DH"))?;
            expect_len(suj_doc, &chain, 6, &join(&path, "DH.links"))?;
            let simulated_position = suj_doc.numbers(arm, "simulated_position", &path)?;
            if simulated_position.len() != chain.links.len() {
                return Err(suj_doc.err(
                    &join(&path, "simulated_position"),
                    format!(
                        "expected {} values, got {}",
                        chain.links.len(),
                        simulated_position.len()
                    ),
                ));
            }
            Ok(SujArmData {
                name: name.to_owned(),
                world_from_suj_base: suj_doc.transform(arm, "world_origin_to_SUJ", &path)?,
                chain,
                suj_tip_from_rcm: suj_doc.transform(arm, "SUJ_tip_to_tool_origin", &path)?,
                simulated_position,
            })
        };
        Ok(DvrkData {
            psm: PsmData {
                chain,
                wrist_from_tooltip,
                jaw_limits_rad,
            },
            ecm: EcmData {
                chain: ecm_chain,
                tip_from_scope,
            },
            suj_ecm: find("ECM")?,
            suj_psm: [find("PSM1")?, find("PSM2")?],
        })
    }
}

fn expect_len(doc: &Doc, chain: &DhChain, n: usize, field: &str) -> Result<(), DataError> {
    if chain.links.len() == n {
        Ok(())
    } else {
        Err(doc.err(
            field,
            format!("expected {n} joints, got {}", chain.links.len()),
        ))
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // values must come through exactly
mod tests {
    use super::*;

    #[test]
    fn comments_are_removed_but_strings_and_lines_kept() {
        let text = "{ // c\n \"a//b\": 1, /* x\n y */ \"c\": \"/*\" }";
        let stripped = strip_json_comments(text);
        let v: Value = serde_json::from_str(&stripped).unwrap();
        assert_eq!(v["a//b"], 1);
        assert_eq!(v["c"], "/*");
        assert_eq!(stripped.lines().count(), text.lines().count());
    }

    #[test]
    fn the_project_copy_loads() {
        let data = DvrkData::load_default().unwrap();
        assert_eq!(data.psm.chain.links.len(), 6);
        assert_eq!(data.ecm.chain.links.len(), 4);
        assert_eq!(data.suj_psm[1].name, "PSM2");
        assert_eq!(data.psm.chain.links[0].offset, std::f64::consts::FRAC_PI_2);
        assert_eq!(data.psm.chain.links[2].limits, Some((0.0, 0.24)));
        assert_eq!(data.psm.jaw_limits_rad, (-0.698132, 1.39626));
    }

    fn files() -> [String; 4] {
        let dir = default_data_dir().unwrap();
        ["PSM.json", "LND.json", "ECM.json", "suj-simulated.json"]
            .map(|f| std::fs::read_to_string(dir.join(f)).unwrap())
    }

    #[test]
    fn malformed_files_name_file_and_field() {
        let [psm, lnd, ecm, suj] = files();
        let bad_type = psm.replacen("\"prismatic\"", "\"hinge\"", 1);
        let e = DvrkData::parse(&bad_type, &lnd, &ecm, &suj)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("PSM.json: DH.joints[2].type:"), "{e}");
        assert!(e.contains("hinge"), "{e}");

        let bad_number = lnd.replacen("\"D\":  0.4162", "\"D\": \"far\"", 1);
        let e = DvrkData::parse(&psm, &bad_number, &ecm, &suj)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("LND.json: DH.joints[0].D: expected a number"),
            "{e}"
        );

        let bad_rotation = suj.replacen(
            "[ 0.0000,  -1.0000,  0.0000]",
            "[ 0.0000,  -2.0000,  0.0000]",
            1,
        );
        let e = DvrkData::parse(&psm, &lnd, &ecm, &bad_rotation)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "suj-simulated.json: arms[0].world_origin_to_SUJ.Rotation: not a rotation"
            ),
            "{e}"
        );

        let not_json = ecm.replacen('{', "[", 1);
        let e = DvrkData::parse(&psm, &lnd, &not_json, &suj)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("ECM.json: not valid JSON"), "{e}");

        let missing = DvrkData::load(Path::new("/nonexistent"))
            .unwrap_err()
            .to_string();
        assert!(
            missing.starts_with("/nonexistent/PSM.json: cannot read"),
            "{missing}"
        );
    }
}
