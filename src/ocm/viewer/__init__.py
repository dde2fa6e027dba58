"""The 3-D viewer in the browser (`ocm view`): scene data from the robot model, replay of run logs,
the page (served on localhost or exported to one self-contained HTML file), the local server."""
