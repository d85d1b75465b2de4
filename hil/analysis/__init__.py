"""What a run's trace says: summary metrics, the paper's claims, reports and figures. Pure
apart from writing the files it is asked to write."""
