/// @file dicom_check.cpp
/// Bounded reading of DICOM files (dicom_check.h).
///
/// Why a walk of our own and not GDCM's: GDCM is the reader that aborts; its stream checks are asserts.
/// Why it refuses only what is cut short: a DICOM file from a scanner or a PACS may bend the standard in
/// ways GDCM tolerates (implicit elements in an explicit data set, private VRs), and refusing such a file
/// here would be worse than GDCM's own error; so an unknown structure ends the walk, not the read.

#include "vdb_isofit/dicom_check.h"

#include "vdb_isofit/errors.h"
#include "vdb_isofit/mapped_file.h"
#include "vdb_isofit/printable.h"

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>


namespace vdb_isofit {

namespace {

constexpr uint32_t kUndefined = 0xFFFFFFFFu;
constexpr int kMaxDepth = 64;

/// The walk could not follow the structure further (not an error: GDCM reads on from there).
struct StopWalk {};

class Walker
{
public:
    Walker(const unsigned char* d, size_t n, const std::string& label) : d(d), n(n), label(label) {}

    void run()
    {
        size_t at = 0;
        if (n >= 132 && std::memcmp(d + 128, "DICM", 4) == 0) at = 132;
        bool explicitVR = true, big = false;
        // File Meta Information: group 0002, explicit VR little endian (PS3.10 7.1)
        std::string syntax;
        const size_t metaStart = at;
        size_t metaEnd = 0; // from the group length (0002,0000), when given
        if (at == n) cut("the File Meta Information", at);
        while (at + 4 <= n && u16(at, false) == 0x0002) {
            const size_t start = at;
            const Element e = header(at, true, false);
            if (e.length == kUndefined) throw StopWalk{};
            value(e, start);
            if (e.element == 0x0000 && e.length == 4) metaEnd = e.value + 4 + u32(e.value, false);
            if (e.element == 0x0010) syntax.assign(reinterpret_cast<const char*>(d + e.value), e.length);
            at = e.value + e.length;
        }
        // GDCM asserts when the file ends inside the meta group its length announces (at an element boundary
        // too), or right after the group (a file of meta information alone). A length that is merely wrong,
        // with the data set after it, is GDCM's to judge.
        if (metaEnd > n) cut("the File Meta Information of " + std::to_string(metaEnd - metaStart) + " bytes", metaStart);
        if (at >= n) cut("the data set after the File Meta Information", at);
        while (!syntax.empty() && (syntax.back() == '\0' || syntax.back() == ' ')) syntax.pop_back();
        if (syntax == "1.2.840.10008.1.2") explicitVR = false;                 // implicit VR little endian
        else if (syntax == "1.2.840.10008.1.2.2") big = true;                  // explicit VR big endian
        else if (syntax == "1.2.840.10008.1.2.1.99") return;                   // deflated: not walked
        else if (syntax.empty() && at + 6 <= n && !is_vr(d + at + 4)) explicitVR = false; // no meta: guess
        dataSet(at, n, explicitVR, big, 0, false);
    }

private:
    struct Element
    {
        uint16_t group = 0, element = 0;
        char vr[2] = {0, 0};
        uint32_t length = 0;
        size_t value = 0;  ///< offset of the value
    };

    static bool is_vr(const unsigned char* p) { return p[0] >= 'A' && p[0] <= 'Z' && p[1] >= 'A' && p[1] <= 'Z'; }
    static bool long_form(const char* vr)
    {
        static const char* const k[] = {"OB", "OD", "OF", "OL", "OV", "OW", "SQ", "SV", "UC", "UN", "UR", "UT", "UV"};
        for (const char* v : k)
            if (vr[0] == v[0] && vr[1] == v[1]) return true;
        return false;
    }
    uint16_t u16(size_t at, bool big) const
    {
        return big ? uint16_t(d[at] << 8 | d[at + 1]) : uint16_t(d[at] | d[at + 1] << 8);
    }
    uint32_t u32(size_t at, bool big) const
    {
        return big ? uint32_t(d[at]) << 24 | uint32_t(d[at + 1]) << 16 | uint32_t(d[at + 2]) << 8 | d[at + 3]
                   : uint32_t(d[at]) | uint32_t(d[at + 1]) << 8 | uint32_t(d[at + 2]) << 16 | uint32_t(d[at + 3]) << 24;
    }
    static std::string tag(uint16_t g, uint16_t e)
    {
        char b[16];
        std::snprintf(b, sizeof b, "(%04X,%04X)", unsigned(g), unsigned(e));
        return b;
    }
    [[noreturn]] void cut(const std::string& what, size_t at) const
    {
        throw InputError("'" + printable(label) + "' is a truncated or corrupt DICOM file: " + what + " at byte " +
                         std::to_string(at) + " runs past its end (" + std::to_string(n) +
                         " bytes); re-export or copy the file again");
    }
    [[noreturn]] void corrupt(const std::string& what, size_t at) const
    {
        throw InputError("'" + printable(label) + "' is a corrupt DICOM file: " + what + " at byte " +
                         std::to_string(at) + "; re-export or copy the file again");
    }
    /// Values GDCM asserts on when it builds the image (gdcmImageHelper.cxx ComputeZSpacingFromIPP,
    /// gdcmPixelFormat.h SetSamplesPerPixel): an Image Orientation (Patient) that is not 6 numbers, a
    /// Samples per Pixel of 0 or above 4.
    void values(const Element& e, size_t start, bool big) const
    {
        if (e.group == 0x0020 && e.element == 0x0037 && e.length > 0) {
            std::string v(reinterpret_cast<const char*>(d + e.value), e.length);
            int count = 0;
            bool ok = true;
            size_t from = 0;
            while (ok) {
                const size_t bs = v.find('\\', from);
                std::string part = v.substr(from, bs == std::string::npos ? std::string::npos : bs - from);
                while (!part.empty() && (part.back() == ' ' || part.back() == '\0')) part.pop_back();
                char* endp = nullptr;
                std::strtod(part.c_str(), &endp);
                ok = !part.empty() && endp && *endp == '\0';
                ++count;
                if (bs == std::string::npos) break;
                from = bs + 1;
            }
            if (!ok || count != 6) corrupt("(0020,0037) Image Orientation (Patient) is not 6 numbers", start);
        }
        if (e.group == 0x0028 && e.element == 0x0002 && e.length == 2) {
            const unsigned spp = u16(e.value, big);
            if (spp == 0 || spp > 4)
                corrupt("(0028,0002) Samples per Pixel is " + std::to_string(spp) + " (1 to 4)", start);
        }
    }
    /// The element header at `at` (group 0002 and the delimiters read little endian as the standard says).
    Element header(size_t at, bool explicitVR, bool big) const
    {
        if (at + 8 > n) cut("a data element header", at);
        Element e;
        const bool le = !big || u16(at, false) == 0x0002;
        e.group = u16(at, !le);
        e.element = u16(at + 2, !le);
        if (e.group == 0xFFFE) { // item and delimiters: tag and a 4-byte length, no VR
            e.length = u32(at + 4, !le);
            e.value = at + 8;
            return e;
        }
        if (!explicitVR) {
            e.length = u32(at + 4, !le);
            e.value = at + 8;
            return e;
        }
        if (!is_vr(d + at + 4)) throw StopWalk{};
        e.vr[0] = char(d[at + 4]);
        e.vr[1] = char(d[at + 5]);
        if (long_form(e.vr)) {
            if (at + 12 > n) cut("the data element header of " + tag(e.group, e.element), at);
            e.length = u32(at + 8, !le);
            e.value = at + 12;
        } else {
            e.length = u16(at + 6, !le);
            e.value = at + 8;
        }
        return e;
    }
    void value(const Element& e, size_t start) const
    {
        if (e.length != kUndefined && e.length > n - e.value)
            cut(tag(e.group, e.element) + "'s value of " + std::to_string(e.length) + " bytes", start);
    }
    /// Elements from `at` to `end` (a defined length) or, `toDelimiter`, up to the item delimiter; returns
    /// the offset after the last element (after the delimiter).
    size_t dataSet(size_t at, size_t end, bool explicitVR, bool big, int depth, bool toDelimiter) const
    {
        if (depth > kMaxDepth) throw StopWalk{};
        while (at < end) {
            const size_t start = at;
            const Element e = header(at, explicitVR, big);
            if (e.group == 0xFFFE) {
                if (e.element == 0xE00D && toDelimiter) return e.value; // item delimitation
                // an item or a sequence delimiter inside an item: GDCM asserts (gdcmDataSet.txx)
                if (toDelimiter) corrupt("an item tag " + tag(e.group, e.element) + " inside an item", start);
                throw StopWalk{}; // elsewhere GDCM's to judge
            }
            if (e.length != kUndefined) {
                value(e, start);
                values(e, start, big);
                const size_t next = e.value + e.length;
                if (next > end) cut(tag(e.group, e.element) + "'s value (beyond its enclosing item)", start);
                if (explicitVR && e.vr[0] == 'S' && e.vr[1] == 'Q') sequence(e.value, next, explicitVR, big, depth + 1);
                at = next;
                continue;
            }
            // Undefined length: a sequence (SQ, or any element in an implicit data set), UN holding an
            // implicit-VR sequence, or encapsulated pixel data: items up to the sequence delimiter.
            const bool sq = !explicitVR || (e.vr[0] == 'S' && e.vr[1] == 'Q');
            const bool un = explicitVR && e.vr[0] == 'U' && e.vr[1] == 'N';
            const bool pixels = e.group == 0x7FE0 && e.element == 0x0010;
            if (!sq && !un && !pixels) throw StopWalk{};
            at = sequence(e.value, kNone, un ? false : explicitVR, big, depth + 1, pixels);
            if (at > end) cut(tag(e.group, e.element) + " (beyond its enclosing item)", start);
        }
        if (toDelimiter) cut("an item without its delimiter", at);
        return at;
    }
    static constexpr size_t kNone = size_t(-1);
    /// Items from `at` to `end` (defined length) or up to the sequence delimiter (end == kNone); returns the
    /// offset after the sequence. `fragments`: encapsulated pixel data (items hold bytes, not data sets).
    size_t sequence(size_t at, size_t end, bool explicitVR, bool big, int depth, bool fragments = false) const
    {
        if (depth > kMaxDepth) throw StopWalk{};
        const size_t stop = end == kNone ? n : end;
        while (at < stop || end == kNone) {
            if (at >= n) cut("a sequence without its delimiter", at);
            const size_t start = at;
            const Element e = header(at, false, big);
            if (e.group != 0xFFFE) throw StopWalk{}; // not an item: GDCM's to judge
            if (e.element == 0xE0DD) {              // sequence delimitation
                if (end != kNone) throw StopWalk{};
                return e.value;
            }
            if (e.element != 0xE000) throw StopWalk{};
            if (e.length == kUndefined) {
                if (fragments) throw StopWalk{};
                at = dataSet(e.value, n, explicitVR, big, depth + 1, true);
            } else {
                value(e, start);
                const size_t next = e.value + e.length;
                if (end != kNone && next > end) cut("an item (beyond its sequence)", start);
                if (!fragments) dataSet(e.value, next, explicitVR, big, depth + 1, false);
                at = next;
            }
            if (end != kNone && at > end) cut("an item (beyond its sequence)", start);
        }
        return at;
    }

    const unsigned char* d;
    size_t n;
    const std::string& label;
};

} // namespace

bool looks_like_dicom(const unsigned char* data, size_t size)
{
    if (size >= 132 && std::memcmp(data + 128, "DICM", 4) == 0) return true;
    // No preamble (PS3.10 allows none only outside files, but old ACR-NEMA-like files exist): a first
    // element of group 0002 or 0008, element below 0x0100, little endian.
    if (size < 8) return false;
    const uint16_t g = uint16_t(data[0] | data[1] << 8), e = uint16_t(data[2] | data[3] << 8);
    return (g == 0x0002 || g == 0x0008) && e < 0x0100;
}

void check_dicom_bytes(const unsigned char* data, size_t size, const std::string& label)
{
    if (!looks_like_dicom(data, size)) return;
    try {
        Walker(data, size, label).run();
    } catch (const StopWalk&) {
        // a structure the walk does not follow: GDCM reads it as it can
    }
}

bool check_dicom_file(const std::string& path)
{
    const detail::MappedFile file(path);
    if (file.status() == detail::MappedFile::Status::MapFailed)
        throw InputError("cannot read '" + printable(path) + "': " + file.reason());
    if (file.status() != detail::MappedFile::Status::Ok) return false; // the reader names the problem
    check_dicom_bytes(file.data(), file.size(), path);
    return looks_like_dicom(file.data(), file.size());
}

} // namespace vdb_isofit
