"""The report's sections, one module per part of the page (their order on the page is
:mod:`jaxresect.report.build`'s): each returns a :class:`~jaxresect.report.page.Section` (its
HTML, its figures written, its entries of ``analysis.json``) and changes nothing else."""

from .budget import budget_section as budget_section
from .cameras import cameras_section as cameras_section
from .clock import frame_times_section as frame_times_section
from .decay import decay_section as decay_section
from .files import files_section as files_section
from .files import overlay_section as overlay_section
from .harmonics import harmonics_section as harmonics_section
from .overview import motion_section as motion_section
from .overview import summary_section as summary_section
from .residuals import residuals_section as residuals_section
from .sensor import sensor_section as sensor_section
from .spectra import spectra_section as spectra_section
from .statistics import statistics_section as statistics_section
