"""Readers and writers of the raw sources a data set is built from.

- ``posinfo``: the corners text file of the UL14 authors (``<name> TN.. TE.. BN.. BE..``);
- ``georef``: an orthophoto's corners from PosInfo.txt, a world file or GeoTIFF tags;
- ``orthophoto``: windowed pixel reads of (tiled) TIFF orthophotos through OpenImageIO;
- ``exif``: GPS position of UAV JPEGs;
- ``flightlog``: UAV frames and GNSS fixes in MCAP flight logs;
- ``positions``: UAV positions from a CSV file.
"""
