"""sdfpack: SDF-Pack bin packing (Pan et al., IROS 2023): command line, benchmark and reports."""

import logging as _logging

# A library's logger: silent unless a command attaches its log.txt (sdfpack.commandlog), so
# a record logged outside one never reaches Python's last-resort stderr handler.
_logging.getLogger(__name__).addHandler(_logging.NullHandler())
