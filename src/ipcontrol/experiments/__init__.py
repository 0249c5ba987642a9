"""Running trials and their files: :func:`run_trial` (a registered controller by name,
or a controller object or factory); ``config.toml`` (TOML), ``trace.parquet``
(Parquet), ``summary.json`` (JSON), written atomically into an output folder that is
never left half-updated (:func:`save_trial`); the thesis's experiments."""

from ipcontrol.experiments.io import CONFIG_FILE as CONFIG_FILE
from ipcontrol.experiments.io import SUMMARY_FILE as SUMMARY_FILE
from ipcontrol.experiments.io import TRACE_FILE as TRACE_FILE
from ipcontrol.experiments.io import atomic_write_bytes as atomic_write_bytes
from ipcontrol.experiments.io import config_from_toml as config_from_toml
from ipcontrol.experiments.io import config_to_toml as config_to_toml
from ipcontrol.experiments.io import read_config as read_config
from ipcontrol.experiments.io import read_summary as read_summary
from ipcontrol.experiments.io import read_trace as read_trace
from ipcontrol.experiments.io import write_config as write_config
from ipcontrol.experiments.io import write_summary as write_summary
from ipcontrol.experiments.io import write_trace as write_trace
from ipcontrol.experiments.output import PLOTS_DIR as PLOTS_DIR
from ipcontrol.experiments.output import TRIAL_FILES as TRIAL_FILES
from ipcontrol.experiments.output import VIDEO_FILE as VIDEO_FILE
from ipcontrol.experiments.output import OutputExists as OutputExists
from ipcontrol.experiments.output import check_out_dir as check_out_dir
from ipcontrol.experiments.output import default_out_dir as default_out_dir
from ipcontrol.experiments.output import save_trial as save_trial
from ipcontrol.experiments.output import staged_output as staged_output
from ipcontrol.experiments.trial import resolve_config as resolve_config
from ipcontrol.experiments.trial import run_trial as run_trial
