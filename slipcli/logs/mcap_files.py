"""The .mcap files of an MCAP log: the file itself, or those a ROS 2 bag folder's
metadata.yaml lists (never a file outside the folder)."""

from __future__ import annotations

from pathlib import Path

from slipcli.errors import ConfigError, LogFormatError

MAX_METADATA_BYTES = 10_000_000


def _listed_names(meta: Path) -> list[str]:
    """`relative_file_paths` of a metadata.yaml ([] if it lists none); YAML aliases are
    refused, so a few hundred bytes cannot expand to gigabytes."""
    import yaml

    if meta.stat().st_size > MAX_METADATA_BYTES:
        raise LogFormatError(f"{meta}: larger than {MAX_METADATA_BYTES // 1_000_000} MB")
    try:
        text = meta.read_text(encoding="utf-8")
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                raise LogFormatError(f"{meta}: YAML aliases (*name) are not allowed")
        info = yaml.safe_load(text) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{meta}: not valid YAML ({str(exc).splitlines()[0]})") from None
    bag = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    names = bag.get("relative_file_paths") if isinstance(bag, dict) else None
    if names is None:
        return []
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise LogFormatError(f"{meta}: relative_file_paths must be a list of file names")
    return names


def mcap_files(path: Path) -> list[Path]:
    """The .mcap files at `path`: a bare file, or a ROS 2 bag folder's (metadata.yaml order)."""
    if not path.is_dir():
        return [path]
    meta = path / "metadata.yaml"
    if not meta.exists():
        raise LogFormatError(f"{path}: a folder without metadata.yaml is not a ROS 2 bag")
    names = [n for n in _listed_names(meta) if n.endswith(".mcap")]
    folder = path.resolve()
    files = []
    for name in names:
        file = path / name
        if Path(name).is_absolute() or folder not in (folder / name).resolve().parents:
            raise LogFormatError(
                f"{meta}: relative_file_paths lists '{name}', outside the bag folder; slipcli"
                " reads only files inside it"
            )
        if not file.is_file():
            raise LogFormatError(f"{meta}: relative_file_paths lists '{name}', which is missing")
        files.append(file)
    files = files or sorted(path.glob("*.mcap"))
    if not files:
        storage = "sqlite3 (.db3)" if list(path.glob("*.db3")) else "none found"
        raise LogFormatError(
            f"{path}: ROS 2 bag without .mcap files (storage: {storage}); record with"
            " `ros2 bag record -s mcap` or convert it"
        )
    return files


def mcap_sources(log_path: Path, with_input: bool, mcap_out: str | Path | None) -> list[Path]:
    """--mcap-out-with-input: the input's MCAP files to copy (none unless `with_input`), for
    the log at `log_path`; refused when `mcap_out` is not given.
    """
    if not with_input:
        return []
    if mcap_out is None:
        raise ConfigError("--mcap-out-with-input copies the input into --mcap-out FILE; give it")
    if not ((log_path / "metadata.yaml").is_file() or log_path.name.lower().endswith(".mcap")):
        kind = "a ROS bag" if log_path.name.lower().endswith((".bag", ".db3")) else "a table"
        raise ConfigError(
            f"{log_path}: --mcap-out-with-input copies the topics of an MCAP file or ROS 2 bag;"
            f" this log is {kind}{_convert_hint(log_path) if kind != 'a table' else ''}"
        )
    if not mcap_files_listed(log_path):
        raise ConfigError(
            f"{log_path}: --mcap-out-with-input copies MCAP files, and this ROS 2 bag is"
            f" stored in sqlite3{_convert_hint(log_path)}"
        )
    return mcap_files(log_path)


def _convert_hint(log_path: Path) -> str:
    name = log_path.name.removesuffix("/").rsplit(".", 1)[0] or "bag"
    return (
        f" (copy it to MCAP first: rosbags-convert --src {log_path} --dst {name}_mcap"
        " --dst-storage mcap)"
    )


def mcap_files_listed(path: Path) -> bool:
    """Whether the bag folder or file at `path` holds MCAP data (a sqlite3 bag does not)."""
    if path.name.lower().endswith(".mcap"):
        return True
    try:
        return bool(mcap_files(path))
    except LogFormatError:
        return False
