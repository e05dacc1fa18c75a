//! Where the project's assets (`config/`, `scenes/`, `kinematics/`) are: one root, found in
//! one place for every crate. In order: a path the operator gave (a flag), the
//! [`ASSETS_ENV`] environment variable, an `assets` directory next to the running binary (an
//! installed console), and the source tree this crate was built from (a checkout).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The environment variable naming the asset directory.
pub const ASSETS_ENV: &str = "SRT_ASSETS";

/// The asset directory the operator named on the command line (`--assets`), set once at
/// start-up, before anything reads an asset.
static FLAG: OnceLock<PathBuf> = OnceLock::new();

/// Sets the command line's asset directory for this process. Once only: a second, different
/// one is refused (assets read before it would have come from elsewhere).
pub fn set_flag(path: PathBuf) -> Result<(), AssetRootError> {
    let set = FLAG.get_or_init(|| path.clone());
    if *set == path {
        Ok(())
    } else {
        Err(AssetRootError::FlagAlreadySet {
            path,
            set: set.clone(),
        })
    }
}

/// No asset directory could be found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AssetRootError {
    /// An asset directory was named explicitly (by a flag or [`ASSETS_ENV`]) but is not a
    /// directory; an explicit choice is never silently replaced by another.
    #[error("the asset directory {} (from {source_name}) is not a directory", path.display())]
    NotADirectory {
        /// What was named.
        path: PathBuf,
        /// Who named it: the flag or the environment variable.
        source_name: String,
    },
    /// `--assets` was given twice in one process, differently.
    #[error("the asset directory is already {} (cannot switch to {})", set.display(), path.display())]
    FlagAlreadySet {
        /// The one asked for now.
        path: PathBuf,
        /// The one in use.
        set: PathBuf,
    },
    /// None of the places searched holds an asset directory.
    #[error(
        "no asset directory found; looked in {} (set {ASSETS_ENV} to the project's assets directory)",
        looked_in.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NotFound {
        /// Every place searched, in order.
        looked_in: Vec<PathBuf>,
    },
}

/// The places an asset root is searched in, in order. [`AssetSearch::current`] fills them
/// from the process; tests fill them by hand.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssetSearch {
    /// A path given on the command line; wins over everything.
    pub flag: Option<PathBuf>,
    /// The value of [`ASSETS_ENV`], if set and not empty.
    pub env: Option<PathBuf>,
    /// The directory of the running binary; its `assets` subdirectory is searched.
    pub exe_dir: Option<PathBuf>,
    /// The project's source tree; its `assets` subdirectory is searched last.
    pub source_tree: PathBuf,
}

impl AssetSearch {
    /// The search this process makes: the flag ([`set_flag`]), [`ASSETS_ENV`], next to
    /// [`std::env::current_exe`], then [`source_tree_dir`].
    pub fn current() -> AssetSearch {
        AssetSearch {
            flag: FLAG.get().cloned(),
            env: env_path(std::env::var_os(ASSETS_ENV)),
            exe_dir: std::env::current_exe()
                .ok()
                .and_then(|exe| exe.parent().map(Path::to_path_buf)),
            source_tree: source_tree_dir(),
        }
    }

    /// The same search with `flag` (if any) in front.
    #[must_use]
    pub fn with_flag(mut self, flag: Option<PathBuf>) -> AssetSearch {
        self.flag = flag;
        self
    }

    /// The first asset directory in search order.
    pub fn find(&self) -> Result<PathBuf, AssetRootError> {
        let explicit = [("the --assets flag", &self.flag), (ASSETS_ENV, &self.env)];
        for (source_name, path) in explicit {
            if let Some(path) = path {
                return if path.is_dir() {
                    Ok(path.clone())
                } else {
                    Err(AssetRootError::NotADirectory {
                        path: path.clone(),
                        source_name: source_name.to_owned(),
                    })
                };
            }
        }
        let looked_in: Vec<PathBuf> = self
            .exe_dir
            .iter()
            .map(|dir| dir.join("assets"))
            .chain(std::iter::once(self.source_tree.join("assets")))
            .collect();
        match looked_in.iter().find(|dir| dir.is_dir()) {
            Some(dir) => Ok(dir.clone()),
            None => Err(AssetRootError::NotFound { looked_in }),
        }
    }
}

/// An environment value as a path: unset and empty both mean "not given".
fn env_path(value: Option<OsString>) -> Option<PathBuf> {
    value.filter(|v| !v.is_empty()).map(PathBuf::from)
}

/// The asset root this process uses (see [`AssetSearch::current`]).
pub fn asset_root() -> Result<PathBuf, AssetRootError> {
    AssetSearch::current().find()
}

/// `relative` under the asset root, e.g. `asset_path("config/console.toml")`.
pub fn asset_path(relative: impl AsRef<Path>) -> Result<PathBuf, AssetRootError> {
    Ok(asset_root()?.join(relative))
}

/// The root of the source tree this crate was built from (the workspace directory): where
/// project-relative paths of a checkout (`policies/bundles`, `.venv`) resolve. Only
/// meaningful on the machine that built the binary.
pub fn source_tree_dir() -> PathBuf {
    // This crate is `app/core` in the workspace.
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    /// A temporary tree with `assets` under `exe/` and `src/`, and a separate `env/` root.
    struct Tree {
        dir: tempfile::TempDir,
    }

    impl Tree {
        fn new() -> Tree {
            let dir = tempfile::tempdir().unwrap();
            for sub in ["exe/assets", "src/assets", "env", "flag"] {
                std::fs::create_dir_all(dir.path().join(sub)).unwrap();
            }
            Tree { dir }
        }

        fn path(&self, sub: &str) -> PathBuf {
            self.dir.path().join(sub)
        }

        fn search(&self) -> AssetSearch {
            AssetSearch {
                flag: None,
                env: Some(self.path("env")),
                exe_dir: Some(self.path("exe")),
                source_tree: self.path("src"),
            }
        }
    }

    #[test]
    fn the_environment_variable_wins_over_the_binary_and_the_source_tree() {
        let tree = Tree::new();
        assert_eq!(tree.search().find().unwrap(), tree.path("env"));
    }

    #[test]
    fn a_flag_wins_over_the_environment_variable() {
        let tree = Tree::new();
        let search = tree.search().with_flag(Some(tree.path("flag")));
        assert_eq!(search.find().unwrap(), tree.path("flag"));
    }

    #[test]
    fn next_to_the_binary_comes_before_the_source_tree() {
        let tree = Tree::new();
        let search = AssetSearch {
            env: None,
            ..tree.search()
        };
        assert_eq!(search.find().unwrap(), tree.path("exe/assets"));
    }

    #[test]
    fn the_source_tree_is_the_last_resort() {
        let tree = Tree::new();
        std::fs::remove_dir(tree.path("exe/assets")).unwrap();
        let search = AssetSearch {
            env: None,
            ..tree.search()
        };
        assert_eq!(search.find().unwrap(), tree.path("src/assets"));
    }

    #[test]
    fn a_missing_root_names_every_place_searched() {
        let tree = Tree::new();
        std::fs::remove_dir(tree.path("exe/assets")).unwrap();
        std::fs::remove_dir(tree.path("src/assets")).unwrap();
        let search = AssetSearch {
            env: None,
            ..tree.search()
        };
        let err = search.find().unwrap_err();
        assert_eq!(
            err,
            AssetRootError::NotFound {
                looked_in: vec![tree.path("exe/assets"), tree.path("src/assets")]
            }
        );
        let message = err.to_string();
        assert!(message.contains(&tree.path("exe/assets").display().to_string()));
        assert!(message.contains(&tree.path("src/assets").display().to_string()));
        assert!(message.contains(ASSETS_ENV), "{message}");
    }

    #[test]
    fn an_environment_variable_naming_no_directory_is_an_error_not_a_fallback() {
        let tree = Tree::new();
        let search = AssetSearch {
            env: Some(tree.path("nowhere")),
            ..tree.search()
        };
        let err = search.find().unwrap_err();
        assert!(
            matches!(&err, AssetRootError::NotADirectory { path, source_name }
                if *path == tree.path("nowhere") && source_name == ASSETS_ENV),
            "{err}"
        );
        assert!(err.to_string().contains("nowhere"), "{err}");
    }

    #[test]
    fn an_empty_environment_variable_is_not_given() {
        assert_eq!(env_path(Some(OsString::new())), None);
        assert_eq!(env_path(None), None);
        assert_eq!(env_path(Some("x".into())), Some(PathBuf::from("x")));
    }

    #[test]
    fn this_checkout_has_an_asset_root_with_the_console_config() {
        let root = AssetSearch {
            env: None,
            ..AssetSearch::current()
        }
        .find()
        .unwrap();
        assert!(
            root.join("config/console.toml").is_file(),
            "{}",
            root.display()
        );
    }
}
