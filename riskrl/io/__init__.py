"""The io layer: directories riskrl writes (``atomic``: ownership, staging, locks, temporary
files; ``guards``: path checks, signals held off), the files of a run directory (``rundir``,
written from the results' own tables, ``worlds.runs``) and files with their checksum inside
(``checked``: a sweep's task results). File names are ``base.files``'. Everything is
re-exported here:
``from riskrl import io`` then ``io.staged_dir``, ``io.write_train``, ``io.read_csv``..."""

from riskrl.base.files import (
    CONFIG,
    MANIFEST,
    MULTIPLIER_CSV,
    MULTIPLIER_SUMMARY_CSV,
    RISK_CSV,
    RISK_SUMMARY_CSV,
    TRAIN_CSV,
)
from riskrl.io.atomic import (
    LOCK,
    MARKER,
    commit,
    foreign_among,
    foreign_entries,
    is_ours,
    locked,
    read_marker,
    record,
    record_all,
    remove_owned,
    remove_stale,
    staged_dir,
    staged_files,
    write_file,
)
from riskrl.io.checked import checked_npz_problem, load_checked_npz, save_checked_npz
from riskrl.io.columns import write_columns
from riskrl.io.guards import RunDirError, check_out_path, check_writable, critical
from riskrl.io.rundir import (
    check_params,
    check_previous_risk,
    check_run_dir,
    new_manifest,
    phase_record,
    read_config,
    read_csv,
    read_diverged,
    read_final_eta,
    read_manifest,
    read_params,
    read_policy,
    read_runs,
    write_risk,
    write_tables,
    write_train,
)
from riskrl.worlds import METHOD_COLUMNS, METHOD_SETTINGS

__all__ = [
    "CONFIG", "LOCK", "MANIFEST", "MARKER", "METHOD_COLUMNS", "METHOD_SETTINGS", "MULTIPLIER_CSV",
    "MULTIPLIER_SUMMARY_CSV", "RISK_CSV", "RISK_SUMMARY_CSV", "TRAIN_CSV", "RunDirError",
    "check_out_path", "check_params", "check_previous_risk", "check_run_dir", "check_writable",
    "commit", "critical", "foreign_among", "foreign_entries", "is_ours", "locked",
    "new_manifest", "phase_record", "read_config", "read_csv", "read_diverged", "read_final_eta",
    "read_manifest", "read_marker", "read_params", "read_policy", "read_runs", "record",
    "record_all", "remove_owned", "remove_stale", "staged_dir", "staged_files",
    "write_columns", "write_file", "write_risk", "write_tables", "write_train", "checked_npz_problem",
    "load_checked_npz",
    "save_checked_npz",
]  # fmt: skip
