"""What results look like on disk and on paper: atomic output files, run files, figures, sweep summaries."""
