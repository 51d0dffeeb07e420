"""pip bpy 4.2 (checked: 4.2.23 LTS) crashes when the Python process exits (SIGSEGV) once any class with a property
``update`` callback has been registered, with or without unregistering it:

    class T(bpy.types.PropertyGroup):
        a: bpy.props.FloatProperty(update=lambda self, context: None)
    bpy.utils.register_class(T)      # … then let Python exit: 139

4.5 and later exit cleanly, and Blender the application quits through its own path. So in 4.2 the matrix run ends
the process itself once pytest has reported (its exit status kept), instead of reaching that teardown.
"""

import os
import sys


def pytest_unconfigure(config):
    bpy = sys.modules.get("bpy")
    if bpy is not None and tuple(bpy.app.version[:2]) < (4, 3):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(getattr(config, "_mls_exitstatus", 0)))


def pytest_sessionfinish(session, exitstatus):
    session.config._mls_exitstatus = exitstatus
