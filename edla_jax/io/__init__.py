"""Result files: what they hold (trajectory arrays, summaries, JSON-ready values), how
they are written (atomically: all of a run's files or none; tidy tables as CSV, Parquet
and netCDF), and the one checkpoint format of long runs.

This layer may import the numeric layers (:mod:`edla_jax.models` ...
:mod:`edla_jax.simulation`) only, and those only for type hints or small helpers; never
the config, the optimiser, the dispersion, plots or the command line.
"""

from .checkpoint import CheckpointError as CheckpointError
from .checkpoint import read_checkpoint as read_checkpoint
from .checkpoint import read_checkpoint_header as read_checkpoint_header
from .checkpoint import write_checkpoint as write_checkpoint
from .geo import footprint_geojson as footprint_geojson
from .geo import footprint_kml as footprint_kml
from .geo import track_geojson as track_geojson
from .geo import track_kml as track_kml
from .geo import trajectory_table as trajectory_table
from .lock import OutputLockedError as OutputLockedError
from .lock import lock_path as lock_path
from .lock import output_lock as output_lock
from .results import STATE_COLUMNS as STATE_COLUMNS
from .results import FLIGHT_STATE_COLUMNS as FLIGHT_STATE_COLUMNS
from .results import TABLE_COLUMNS as TABLE_COLUMNS
from .results import TRAJECTORY_ARRAY_NAMES as TRAJECTORY_ARRAY_NAMES
from .results import UNIT_SUFFIXES as UNIT_SUFFIXES
from .results import end_state as end_state
from .results import final_fields as final_fields
from .results import first_nonfinite as first_nonfinite
from .results import outcome_summary as outcome_summary
from .results import peak_entry as peak_entry
from .results import statistics_in_degrees as statistics_in_degrees
from .results import table_of as table_of
from .results import to_jsonable as to_jsonable
from .results import trajectory_arrays as trajectory_arrays
from .results import trajectory_summary as trajectory_summary
from .results import unit_stem as unit_stem
from .results import wrap_deg as wrap_deg
from .tables import FORMATS as FORMATS
from .tables import Dataset as Dataset
from .tables import FormatError as FormatError
from .tables import SampleTable as SampleTable
from .tables import long_name_of as long_name_of
from .tables import read_netcdf as read_netcdf
from .tables import read_parquet as read_parquet
from .tables import require_formats as require_formats
from .tables import table_csv as table_csv
from .tables import unit_of as unit_of
from .tables import write_netcdf as write_netcdf
from .tables import write_parquet as write_parquet
from .toml_text import toml_text as toml_text
from .writer import OutputFolderError as OutputFolderError
from .writer import ResultWriter as ResultWriter
from .writer import check_output_folder as check_output_folder
