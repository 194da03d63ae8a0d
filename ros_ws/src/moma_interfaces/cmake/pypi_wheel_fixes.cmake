# The PyPI ROS wheels' exported CMake targets name the wheel builder's Python and NumPy headers
# (/opt/python/cp311-cp311/...), which do not exist here: point them at this interpreter's. No-op with a
# system ROS 2 install.
set(_wheel_python "/opt/python/cp311-cp311")
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_t ${_imported})
  get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "${_wheel_python}")
    string(REPLACE "${_wheel_python}/lib/python3.11/site-packages/numpy/_core/include" "${Python3_NumPy_INCLUDE_DIRS}" _inc "${_inc}")
    string(REPLACE "${_wheel_python}/include/python3.11" "${Python3_INCLUDE_DIRS}" _inc "${_inc}")
    set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_inc}")
  endif()
endforeach()
