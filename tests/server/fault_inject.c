/* A full disk for one file, on demand: an LD_PRELOAD library for the server
 * tests. While the file named by GRANFLOW_FAULT_FLAG exists, every write to a
 * file whose path contains GRANFLOW_FAULT_MATCH fails with ENOSPC, as it does
 * on a full disk; other files are written as usual. Without the variables it
 * changes nothing. (tests/server/server_test.py, scenario journal_full.) */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

static int full(int fd) {
  const char* flag = getenv("GRANFLOW_FAULT_FLAG");
  const char* match = getenv("GRANFLOW_FAULT_MATCH");
  if (flag == NULL || match == NULL || access(flag, F_OK) != 0) return 0;
  char link[64], path[4096];
  snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  const ssize_t n = readlink(link, path, sizeof path - 1);
  if (n <= 0) return 0;
  path[n] = '\0';
  return strstr(path, match) != NULL;
}

typedef ssize_t (*write_fn)(int, const void*, size_t);
typedef ssize_t (*pwrite_fn)(int, const void*, size_t, off_t);
typedef ssize_t (*writev_fn)(int, const struct iovec*, int);

#define REAL(name, type) \
  static type real_##name = NULL; \
  if (real_##name == NULL) real_##name = (type)dlsym(RTLD_NEXT, #name)

ssize_t write(int fd, const void* buf, size_t count) {
  REAL(write, write_fn);
  if (full(fd)) return errno = ENOSPC, -1;
  return real_write(fd, buf, count);
}

ssize_t pwrite(int fd, const void* buf, size_t count, off_t offset) {
  REAL(pwrite, pwrite_fn);
  if (full(fd)) return errno = ENOSPC, -1;
  return real_pwrite(fd, buf, count, offset);
}

ssize_t pwrite64(int fd, const void* buf, size_t count, off_t offset) {
  REAL(pwrite64, pwrite_fn);
  if (full(fd)) return errno = ENOSPC, -1;
  return real_pwrite64(fd, buf, count, offset);
}

ssize_t writev(int fd, const struct iovec* iov, int n) {
  REAL(writev, writev_fn);
  if (full(fd)) return errno = ENOSPC, -1;
  return real_writev(fd, iov, n);
}
