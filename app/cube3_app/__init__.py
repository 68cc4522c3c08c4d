"""The front door: the `cube3` command (serve, render, scan, view, and commands other packages
register, such as `bench`), the browser viewer (cube3_app.web) and the demo (cube3_app.demo).

The top of the Python layers: it uses the device (cube3), the server (cube3_server) and the
client library (cube3_client); nothing below imports it.
"""
