"""Analysis of the 6DOF: statistics, spectra, harmonics, RAOs, free decay, sensor comparison,
and export of the motion table.

Everything here works on NumPy arrays (SciPy for Welch spectra and non-linear least squares) and
treats invalid frames (``status != 0``, NaN) as gaps.  Units follow the motion table: metres for
surge, sway, heave and degrees for roll, pitch, yaw; frequencies in Hz, periods in seconds,
phases in degrees (cosine phase, ``x = A cos(2 pi f (t - t_ref) + phase)``).
"""

from ..io import SensorRecord as SensorRecord
from ..io import WaveRecord as WaveRecord
from ..io import read_sensor as read_sensor
from ..io import read_wave_record as read_wave_record
from ..io import write_sensor as write_sensor
from ..io import write_wave_record as write_wave_record
from ..io.export import COLUMN_UNITS as COLUMN_UNITS
from ..io.export import EXPORT_FORMATS as EXPORT_FORMATS
from ..io.export import column_unit as column_unit
from ..io.export import export_motion as export_motion
from ._clock import ClockOffset as ClockOffset
from ._clock import estimate_clock_offset as estimate_clock_offset
from ._compare import AxisAgreement as AxisAgreement
from ._compare import SensorComparison as SensorComparison
from ._compare import bland_altman as bland_altman
from ._compare import compare_with_sensor as compare_with_sensor
from ._decay import FreeDecay as FreeDecay
from ._decay import free_decay as free_decay
from ._harmonic import HarmonicFit as HarmonicFit
from ._harmonic import harmonic_fit as harmonic_fit
from ._prism import point_track as point_track
from ._rao import RaoEstimate as RaoEstimate
from ._rao import SpectralRao as SpectralRao
from ._rao import regular_wave_rao as regular_wave_rao
from ._rao import spectral_rao as spectral_rao
from ._rao import transfer_function as transfer_function
from ._rao import wave_record_rao as wave_record_rao
from ._rigid import RigidTransform as RigidTransform
from ._rigid import fit_rigid_transform as fit_rigid_transform
from ._rigid import read_transform as read_transform
from ._series import DOF_UNITS as DOF_UNITS
from ._series import DOFS as DOFS
from ._series import MotionSeries as MotionSeries
from ._series import fill_gaps as fill_gaps
from ._series import has_raw as has_raw
from ._series import motion_series as motion_series
from ._series import resample as resample
from ._spectra import CrossSpectrum as CrossSpectrum
from ._spectra import DominantPeak as DominantPeak
from ._spectra import Spectrum as Spectrum
from ._spectra import cross_spectrum as cross_spectrum
from ._spectra import dominant_periods as dominant_periods
from ._spectra import welch_spectrum as welch_spectrum
from ._statistics import DofStatistics as DofStatistics
from ._statistics import dof_statistics as dof_statistics
from ._statistics import motion_statistics as motion_statistics
from ._statistics import zero_crossing_cycles as zero_crossing_cycles
