# Python tools. mirrorcal-import-rosbag (tools/mirrorcal_import_rosbag.py, docs/rosbag.md) is
# copied to <build>/bin, where the tests run it, and installed to <prefix>/bin. It runs on
# Debian's /usr/bin/python3 (python3-rosbag, python3-numpy); nothing here needs them at build
# time. plot_study.py is installed by apps/ (the mirrorcal binary finds it).
configure_file(mirrorcal_import_rosbag.py
  ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_BINDIR}/mirrorcal-import-rosbag COPYONLY
  FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE
                   WORLD_READ WORLD_EXECUTE)
install(PROGRAMS mirrorcal_import_rosbag.py
  DESTINATION ${CMAKE_INSTALL_BINDIR}
  RENAME mirrorcal-import-rosbag)
