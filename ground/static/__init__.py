"""Console web assets (HTML, JS, CSS), a package so that they ship in the wheel."""
