"""What is not the library: `phongfit bench` (bench, bench_gl, bench_report) and the lecture's
quiz (quiz). They use the library's public API and a few of its internals; nothing in the
library imports them."""
