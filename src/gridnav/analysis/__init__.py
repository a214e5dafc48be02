"""Analysis of run folders: path metrics, statistics, figures, reports and the README's tables.
Imports ``gridnav.runfolder`` and the layers below it."""
