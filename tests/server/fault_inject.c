/* A full or read-only disk for some files, on demand: an LD_PRELOAD library
 * for the server tests. While the file named by GRANFLOW_FAULT_FLAG exists,
 * every write to a file whose path contains GRANFLOW_FAULT_MATCH fails, as it
 * does on a full disk (ENOSPC, the default) or a read-only one
 * (GRANFLOW_FAULT_ERRNO=EROFS: then opening such a file for writing, creating
 * one and making a directory there fail too); other files are written as
 * usual. Without the variables it changes nothing. The engine, a child of the
 * server, inherits it. (tests/server/server_test.py: journal_full,
 * disk_full_queued, read_only_jobs_dir.) */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

static int active(void) {
  const char* flag = getenv("GRANFLOW_FAULT_FLAG");
  return flag != NULL && getenv("GRANFLOW_FAULT_MATCH") != NULL && access(flag, F_OK) == 0;
}

static int fault_errno(void) {
  const char* e = getenv("GRANFLOW_FAULT_ERRNO");
  return e != NULL && strcmp(e, "EROFS") == 0 ? EROFS : ENOSPC;
}

static int matches(const char* path) {
  return path != NULL && strstr(path, getenv("GRANFLOW_FAULT_MATCH")) != NULL;
}

static int full(int fd) {
  if (!active()) return 0;
  char link[64], path[4096];
  snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  const ssize_t n = readlink(link, path, sizeof path - 1);
  if (n <= 0) return 0;
  path[n] = '\0';
  return matches(path);
}

/* A read-only disk refuses to open a file there for writing or to make one.
 * (A relative path is taken as it is: the server and engine name theirs in
 * full or relative to a job directory whose name the match holds.) */
static int read_only(const char* path, int flags) {
  if (!active() || fault_errno() != EROFS) return 0;
  if ((flags & (O_WRONLY | O_RDWR | O_CREAT | O_TRUNC)) == 0) return 0;
  char cwd[4096];
  if (matches(path)) return 1;
  return path[0] != '/' && getcwd(cwd, sizeof cwd) != NULL && matches(cwd);
}

typedef ssize_t (*write_fn)(int, const void*, size_t);
typedef ssize_t (*pwrite_fn)(int, const void*, size_t, off_t);
typedef ssize_t (*writev_fn)(int, const struct iovec*, int);
typedef int (*open_fn)(const char*, int, ...);
typedef int (*openat_fn)(int, const char*, int, ...);
typedef int (*mkdir_fn)(const char*, mode_t);

#define REAL(name, type) \
  static type real_##name = NULL; \
  if (real_##name == NULL) real_##name = (type)dlsym(RTLD_NEXT, #name)

ssize_t write(int fd, const void* buf, size_t count) {
  REAL(write, write_fn);
  if (full(fd)) return errno = fault_errno(), -1;
  return real_write(fd, buf, count);
}

ssize_t pwrite(int fd, const void* buf, size_t count, off_t offset) {
  REAL(pwrite, pwrite_fn);
  if (full(fd)) return errno = fault_errno(), -1;
  return real_pwrite(fd, buf, count, offset);
}

ssize_t pwrite64(int fd, const void* buf, size_t count, off_t offset) {
  REAL(pwrite64, pwrite_fn);
  if (full(fd)) return errno = fault_errno(), -1;
  return real_pwrite64(fd, buf, count, offset);
}

ssize_t writev(int fd, const struct iovec* iov, int n) {
  REAL(writev, writev_fn);
  if (full(fd)) return errno = fault_errno(), -1;
  return real_writev(fd, iov, n);
}

#define OPEN(name)                                              \
  int name(const char* path, int flags, ...) {                  \
    REAL(name, open_fn);                                        \
    mode_t mode = 0;                                            \
    if (flags & (O_CREAT | O_TMPFILE)) {                        \
      va_list ap;                                               \
      va_start(ap, flags);                                      \
      mode = va_arg(ap, mode_t);                                \
      va_end(ap);                                               \
    }                                                           \
    if (read_only(path, flags)) return errno = EROFS, -1;       \
    return real_##name(path, flags, mode);                      \
  }
OPEN(open)
OPEN(open64)

#define OPENAT(name)                                            \
  int name(int dir, const char* path, int flags, ...) {         \
    REAL(name, openat_fn);                                      \
    mode_t mode = 0;                                            \
    if (flags & (O_CREAT | O_TMPFILE)) {                        \
      va_list ap;                                               \
      va_start(ap, flags);                                      \
      mode = va_arg(ap, mode_t);                                \
      va_end(ap);                                               \
    }                                                           \
    if (read_only(path, flags)) return errno = EROFS, -1;       \
    return real_##name(dir, path, flags, mode);                 \
  }
OPENAT(openat)
OPENAT(openat64)

int mkdir(const char* path, mode_t mode) {
  REAL(mkdir, mkdir_fn);
  if (active() && matches(path)) return errno = fault_errno(), -1;
  return real_mkdir(path, mode);
}

/* libstdc++'s std::ofstream opens through fopen (whose open inside glibc is
 * not interposable), then writes through write(). */
typedef FILE* (*fopen_fn)(const char*, const char*);
static int writing_mode(const char* mode) {
  return strchr(mode, 'w') != NULL || strchr(mode, 'a') != NULL || strchr(mode, '+') != NULL;
}
#define FOPEN(name)                                                                  \
  FILE* name(const char* path, const char* mode) {                                   \
    REAL(name, fopen_fn);                                                            \
    if (writing_mode(mode) && read_only(path, O_WRONLY)) return errno = EROFS, NULL; \
    return real_##name(path, mode);                                                  \
  }
FOPEN(fopen)
FOPEN(fopen64)
