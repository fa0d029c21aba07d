"""The lighting lab (`phongfit lab`): the lecture's interactive ShadedCylinder as a local web page,
every frame rendered by phongfit on the server."""
