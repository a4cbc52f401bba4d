//! Frame sources behind one interface: V4L2 cameras, image folders, TUM RGB-D
//! sequences and the built-in simulator. Filled by the edge-daemon issue.
